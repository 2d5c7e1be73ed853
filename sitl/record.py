"""`python -m sitl.record --out FLIGHT.mcap`: records every vehicle's telemetry from Zenoh into an
MCAP file that Foxglove and PlotJuggler open as a ROS 2 recording (docs/ros2.md).

What it records: every ROS 2 topic on rmw_zenoh data keys of the domain (`--ros2` SITLs, any
rmw_zenoh node): channel = the topic's fully qualified name, schema = its type's .msg definition
(encoding ros2msg, rosbags' Jazzy type store), messages = the CDR bytes as they came; and the
SITL's JSON samples under the key prefix (channel = the key, message encoding json). log_time is
the simulated time (ns) of a message: a ROS 2 message's stamp (header.stamp, Clock's clock), a
JSON sample's t_us, else the last simulated time seen; publish_time the time of reception (ns
since the Unix epoch), by which sitl.replay paces. It stops
on Ctrl-C, SIGTERM or after --seconds, and closes the file whole.

`python -m sitl.record --from-tlog F.tlog --out F.mcap` converts a telemetry log instead: its
HIL_STATE_QUATERNION messages (every frame of a lock-step run) become /clock, NS/odom, NS/pose and
/tf, stamped with their time_usec (sitl.tlog_mcap).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

from wire import ros2_graph as graph
from wire.mcap_writer import McapWriter
from wire.zenoh import DEFAULT_PREFIX

from .zenoh_session import add_session_arguments


def stamp_ns(message) -> int | None:
    """The simulated time of a ROS 2 message, ns: its header.stamp, Clock's clock; else None."""
    stamp = getattr(getattr(message, "header", None), "stamp", None) or getattr(message, "clock", None)
    return None if stamp is None else stamp.sec * 1_000_000_000 + stamp.nanosec


def record(session, recorder: McapWriter, domain_id: int, prefix: str, stop: threading.Event) -> None:
    """Subscribes and writes until `stop` is set."""
    import orjson

    from wire.ros2_messages import deserialize

    latest = [0]
    """The simulated time last seen, ns: the log_time of a JSON sample without t_us (params)."""

    def on_ros2(sample) -> None:
        parsed = graph.parse_data_key(str(sample.key_expr))
        if parsed is None:
            return
        _, topic, ros_type, _ = parsed
        data = sample.payload.to_bytes()
        now = time.time_ns()
        try:
            log_time = stamp_ns(deserialize(data, ros_type))
        except Exception:  # a type this store lacks, or bytes that are not its CDR: kept as they came
            log_time = None
        try:
            if log_time is not None:
                latest[0] = log_time
            recorder.ros2(topic, ros_type, data, latest[0] if log_time is None else log_time, now)
        except Exception as e:  # noqa: BLE001 - one bad sample must not stop a recording
            print(f"sitl.record: {topic}: {e}", file=sys.stderr)

    def on_json(sample) -> None:
        if not str(sample.encoding).startswith("application/json"):
            return  # the zenoh-bridge-ros2dds keys of ROS 2 topics under the prefix: recorded as ROS 2
        data = sample.payload.to_bytes()
        try:
            t_us = orjson.loads(data).get("t_us")
        except (orjson.JSONDecodeError, AttributeError):
            t_us = None
        if isinstance(t_us, int):
            latest[0] = t_us * 1000
        recorder.json(str(sample.key_expr), data, latest[0], time.time_ns())

    subscribers = [session.declare_subscriber(f"{domain_id}/**", on_ros2),
                   session.declare_subscriber(f"{prefix}/**", on_json)]
    while not stop.wait(0.1):
        pass
    for s in subscribers:
        s.undeclare()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sitl.record", description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, metavar="FILE.mcap")
    parser.add_argument("--from-tlog", metavar="FILE.tlog", help="convert this telemetry log instead of recording")
    parser.add_argument("--ros2-namespace", default="/quadsitl/vehicle1",
                        help="with --from-tlog: the vehicle's namespace (default /quadsitl/vehicle1)")
    parser.add_argument("--ros2-domain-id", type=int, metavar="N", help="default $ROS_DOMAIN_ID, else 0")
    parser.add_argument("--zenoh-prefix", default=DEFAULT_PREFIX, help="the JSON samples' key prefix")
    parser.add_argument("--seconds", type=float, help="stop after this long (default: at Ctrl-C)")
    add_session_arguments(parser)
    args = parser.parse_args(argv)
    try:
        if args.from_tlog:
            from .tlog_mcap import convert

            n = convert(args.from_tlog, args.out, graph.check_name(args.ros2_namespace, "--ros2-namespace"))
            print(f"{args.out}: {n} messages from {args.from_tlog}")
            return 0
        from .zenoh_session import open_session, session_config

        domain = graph.domain_id(args.ros2_domain_id, os.environ)
        session = open_session(session_config(args, serves=False))
        out = open(args.out, "wb")
        recorder = McapWriter(out)
    except (ValueError, OSError) as e:
        print(f"sitl.record: error: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    if args.seconds is not None:
        threading.Timer(args.seconds, stop.set).start()
    print(f"recording to {args.out}", flush=True)
    try:
        record(session, recorder, domain, args.zenoh_prefix, stop)
    finally:
        recorder.close()
        out.close()
        session.close()
    print(f"{args.out}: {recorder.count} messages", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
