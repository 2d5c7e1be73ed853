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

from . import ros2_graph as graph
from .zenoh_session import DEFAULT_PREFIX, add_session_arguments

PROFILE = "ros2"


def ros_type_of(dds_type: str) -> str:
    """'nav_msgs::msg::dds_::Odometry_' -> 'nav_msgs/msg/Odometry'; ValueError if not of that form."""
    package, kind, dds, name = dds_type.split("::") if dds_type.count("::") == 3 else ("", "", "", "")
    if dds != "dds_" or not name.endswith("_") or not package:
        raise ValueError(f"not a ROS 2 DDS type name: {dds_type!r}")
    return f"{package}/{kind}/{name[:-1]}"


def parse_data_key(key: str) -> tuple[int, str, str, str] | None:
    """(domain id, fully qualified topic, ROS 2 type, type hash) of an rmw_zenoh data key, or None."""
    chunks = key.split("/")
    if len(chunks) < 4 or not chunks[0].isdigit() or not chunks[-1].startswith("RIHS01_"):
        return None
    try:
        ros_type = ros_type_of(chunks[-2])
    except ValueError:
        return None
    return int(chunks[0]), "/" + "/".join(chunks[1:-2]), ros_type, chunks[-1]


class McapRecorder:
    """Writes ROS 2 (CDR) and JSON messages into an MCAP file, registering schemas and channels
    as they first appear. Thread-safe (Zenoh calls back from its own threads)."""

    def __init__(self, path: str):
        from mcap.writer import Writer

        self._file = open(path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile=PROFILE, library="quadsitl sitl.record")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self.count = 0

    def ros2(self, topic: str, ros_type: str, cdr: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        from .ros2_messages import msgdef

        with self._lock:
            schema = self._schemas.get(ros_type)
            if schema is None:
                schema = self._schemas[ros_type] = self._writer.register_schema(
                    name=ros_type, encoding="ros2msg", data=msgdef(ros_type).encode())
            self._add(topic, "cdr", schema, cdr, log_time_ns, publish_time_ns)

    def json(self, key: str, payload: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        with self._lock:
            self._add(key, "json", 0, payload, log_time_ns, publish_time_ns)

    def _add(self, topic, encoding, schema, data, log_time_ns, publish_time_ns):
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=schema)
        self._writer.add_message(channel_id=channel, log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns, sequence=self.count)
        self.count += 1

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._writer.finish()
                self._file.close()


def stamp_ns(message) -> int | None:
    """The simulated time of a ROS 2 message, ns: its header.stamp, Clock's clock; else None."""
    stamp = getattr(getattr(message, "header", None), "stamp", None) or getattr(message, "clock", None)
    return None if stamp is None else stamp.sec * 1_000_000_000 + stamp.nanosec


def record(session, recorder: McapRecorder, domain_id: int, prefix: str, stop: threading.Event) -> None:
    """Subscribes and writes until `stop` is set."""
    import orjson

    from .ros2_messages import deserialize

    latest = [0]
    """The simulated time last seen, ns: the log_time of a JSON sample without t_us (params)."""

    def on_ros2(sample) -> None:
        parsed = parse_data_key(str(sample.key_expr))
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
    parser.add_argument("--ros2-domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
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

        session = open_session(session_config(args, serves=False))
        recorder = McapRecorder(args.out)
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
        record(session, recorder, args.ros2_domain_id, args.zenoh_prefix, stop)
    finally:
        recorder.close()
        session.close()
    print(f"{args.out}: {recorder.count} messages", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
