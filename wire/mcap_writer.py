"""MCAP files of ROS 2 and JSON messages, as Foxglove and PlotJuggler open them (mcap's writer).

Profile "ros2"; a ROS 2 channel per topic (message encoding cdr, its schema the type's .msg
definition, encoding ros2msg), a JSON channel per key (message encoding json, no schema). Times
in ns: log_time the simulated time, publish_time when the message was received or made. The
writer writes into a binary stream its caller opened and closes (no file is opened here).
"""
from __future__ import annotations

import threading

from .ros2_messages import TOPICS, Builder, msgdef, serialize, topic_name

PROFILE = "ros2"


class McapWriter:
    """Writes ROS 2 (CDR) and JSON messages into an MCAP file, registering schemas and channels
    as they first appear. Thread-safe (Zenoh calls back from its own threads)."""

    def __init__(self, stream):
        """stream: a binary file object open for writing (the caller closes it after close())."""
        from mcap.writer import Writer

        self._writer = Writer(stream)
        self._finished = False
        self._writer.start(profile=PROFILE, library="quadsitl")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self.count = 0

    def ros2(self, topic: str, ros_type: str, cdr: bytes, log_time_ns: int, publish_time_ns: int) -> None:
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
        """Writes the summary and footer (once); the stream stays open."""
        with self._lock:
            if not self._finished:
                self._finished = True
                self._writer.finish()


STATE_TOPICS = ("clock", "odom", "pose", "tf", "motors")
"""What write_states writes of each state (sitl.ros2_messages.TOPICS' names)."""


def write_states(stream, namespace: str, states, topics=STATE_TOPICS) -> int:
    """An MCAP file, written into the binary `stream`, of the ROS 2 messages of `topics` for each state of `states` (objects with the
    views sitl.ros2_messages.Builder reads: t_us, pos_enu_m, vel_enu_mps, quat_wxyz_enu_flu,
    rates_radps_flu, and for motors rotor_radps and volts_v), log and publish time the state's
    simulated time. Returns the number of messages."""
    builder = Builder(namespace)
    kinds = {what: (topic_name(namespace, topic), ros_type) for what, topic, ros_type in TOPICS}
    writer = McapWriter(stream)
    try:
        for state in states:
            t_ns = state.t_us * 1000
            for what in topics:
                name, ros_type = kinds[what]
                message = builder.clock(state.t_us) if what == "clock" else getattr(builder, what)(state)
                writer.ros2(name, ros_type, serialize(message, ros_type), t_ns, t_ns)
    finally:
        writer.close()
    return writer.count
