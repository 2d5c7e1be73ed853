"""`python -m sitl.replay FLIGHT.mcap [--speed X]`: publishes a recording (sitl.record's) on Zenoh
again, so that the view, `sitl.watch` and ROS 2 see the flight again (docs/ros2.md).

Messages go out in the file's order, paced by their publish_time (sitl.record's time of reception;
gaps divided by --speed; a time that goes back is not waited for). ROS 2 channels (message encoding cdr) are
published as sitl.ros2_publisher publishes them: on the rmw_zenoh data key with its attachment,
under the liveliness tokens of a node REPLAY_NODE in the root namespace with one publisher per
channel, and on the zenoh-bridge-ros2dds key; JSON channels on their key (encoding application/json).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time

from wire import ros2_graph as graph
from wire.ros2_messages import type_hash
from .zenoh_session import add_session_arguments

REPLAY_NODE = "quadsitl_replay"
QOS = graph.Qos(reliable=True, transient_local=False, depth=10)


class Replayer:
    """Declares, for each channel of a recording, what publishes it, and puts its messages."""

    def __init__(self, session, domain_id: int):
        self._session = session
        self._domain = domain_id
        self._zid = str(session.info.zid())
        self._tokens = [session.liveliness().declare_token(graph.node_token(domain_id, self._zid, "/", REPLAY_NODE))]
        self._channels: dict[int, tuple] = {}

    def put(self, channel, schema, data: bytes) -> None:
        import zenoh

        entry = self._channels.get(channel.id)
        if entry is None:
            entry = self._channels[channel.id] = self._declare(channel, schema)
        kind, publishers, state = entry
        if kind == "json":
            publishers[0].put(data, encoding=zenoh.Encoding.APPLICATION_JSON)
            return
        state[0] += 1
        publishers[0].put(data, attachment=graph.attachment(state[0], time.time_ns(), state[1]))
        publishers[1].put(data)

    def _declare(self, channel, schema) -> tuple:
        s = self._session
        if channel.message_encoding == "json":
            return "json", [s.declare_publisher(channel.topic)], None
        if channel.message_encoding != "cdr" or schema is None:
            raise ValueError(f"channel {channel.topic}: message encoding {channel.message_encoding!r} "
                             f"(expected cdr with a ros2msg schema, or json)")
        topic, ros_type = graph.check_name(channel.topic, "channel"), schema.name
        digest = type_hash(ros_type)
        token = graph.publisher_token(self._domain, self._zid, "/", REPLAY_NODE, len(self._tokens), topic,
                                      ros_type, digest, QOS)
        self._tokens.append(s.liveliness().declare_token(token))
        publishers = [s.declare_publisher(graph.data_key(self._domain, topic, ros_type, digest)),
                      s.declare_publisher(graph.bridge_key(topic))]
        return "cdr", publishers, [0, graph.gid(token)]

    def close(self) -> None:
        for token in self._tokens:
            token.undeclare()


def replay(path: str, replayer: Replayer, speed: float, sleep=time.sleep) -> int:
    """Publishes every message of the file in order; returns how many."""
    from mcap.reader import make_reader

    count, last_ns = 0, None
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if last_ns is not None and message.publish_time > last_ns:
                sleep((message.publish_time - last_ns) / 1e9 / speed)
            last_ns = message.publish_time
            replayer.put(channel, schema, message.data)
            count += 1
    return count


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sitl.replay", description=__doc__.split("\n")[0])
    parser.add_argument("mcap", metavar="FLIGHT.mcap")
    parser.add_argument("--speed", type=float, default=1.0, help="times the recorded pace (default 1)")
    parser.add_argument("--ros2-domain-id", type=int, metavar="N", help="default $ROS_DOMAIN_ID, else 0")
    parser.add_argument("--wait", type=float, default=1.0, metavar="S",
                        help="seconds to wait after joining Zenoh, for subscribers to be found (default 1)")
    add_session_arguments(parser)
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    if not args.speed > 0:
        print(f"sitl.replay: error: --speed {args.speed}: must be positive", file=sys.stderr)
        return 2
    try:
        from .zenoh_session import open_session, session_config

        if not os.path.isfile(args.mcap):
            raise ValueError(f"{args.mcap}: no such file")
        domain = graph.domain_id(args.ros2_domain_id, os.environ)
        session = open_session(session_config(args, serves=False))
    except ValueError as e:
        print(f"sitl.replay: error: {e}", file=sys.stderr)
        return 2
    replayer = Replayer(session, domain)
    try:
        time.sleep(args.wait)
        n = replay(args.mcap, replayer, args.speed)
    except KeyboardInterrupt:
        return 0
    except Exception as e:  # noqa: BLE001 - a damaged or foreign file: one line, exit 2
        print(f"sitl.replay: error: {args.mcap}: {e}", file=sys.stderr)
        return 2
    finally:
        replayer.close()
        session.close()
    print(f"{args.mcap}: {n} messages replayed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
