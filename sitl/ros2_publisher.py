"""The SITL's ROS 2 topics on a Zenoh session (`--ros2`, docs/ros2.md): run by the Zenoh publisher
process (sitl.zenoh_publisher), never by the lock-step loop.

One ROS 2 node, SITL_NODE in the vehicle's namespace, with a publisher per topic of
sitl.ros2_messages.TOPICS, shown as rmw_zenoh_cpp shows them (sitl.ros2_graph): the node's and each
publisher's liveliness token, each sample on the rmw_zenoh data key with its attachment, and the
same CDR bytes on the key zenoh-bridge-ros2dds routes to DDS. A topic nobody subscribes to on
either key is not built (Zenoh's matching status). /clock and /tf are absolute names: every
vehicle alone publishes them (its own body frame in /tf); in a fleet (`--fleet`) every member
publishes /tf and its own topics, and one node of the fleet's (Ros2Clock) the world's /clock.
"""
from __future__ import annotations

import logging
import time

import zenoh

from wire import ros2_graph as graph
from wire.ros2_messages import TOPICS, Builder, serialize, topic_name, type_hash
from .sensors import SensorParams, SensorSuite
from .sensors.noise import std_per_sample

SITL_NODE = "sitl"
QOS = graph.Qos(reliable=True, transient_local=False, depth=10)
"""Every topic's QoS: reliable, volatile, keep-last 10."""
log = logging.getLogger("sitl.zenoh")


class _Node:
    """A ROS 2 node SITL_NODE in `namespace` with a publisher per (what, topic, ROS type) of
    `topics`, declared on `session` as rmw_zenoh_cpp declares them: the node's and each publisher's
    liveliness token, the node's entity id `node_id` and its publishers' the next ones (entity ids
    are unique within a session: a second node on it starts at `next_id`)."""

    def __init__(self, session: zenoh.Session, namespace: str, domain_id: int, topics, node_id: int = 0):
        """namespace: fully qualified (graph.check_name)."""
        self.namespace = namespace
        self.domain_id = domain_id
        self.next_id = node_id + len(topics) + 1
        zid = str(session.info.zid())
        self.tokens = [graph.node_token(domain_id, zid, namespace, SITL_NODE, node_id)]
        self.keys: dict[str, tuple[str, str]] = {}
        """what -> (rmw_zenoh data key, zenoh-bridge-ros2dds key)."""
        self._topics: dict[str, _Topic] = {}
        for entity_id, (what, topic, ros_type) in enumerate(topics, start=node_id + 1):
            name = topic_name(namespace, topic)
            digest = type_hash(ros_type)
            token = graph.publisher_token(domain_id, zid, namespace, SITL_NODE, entity_id, name, ros_type, digest, QOS,
                                          node_id)
            self.tokens.append(token)
            keys = (graph.data_key(domain_id, name, ros_type, digest), graph.bridge_key(name))
            self.keys[what] = keys
            self._topics[what] = _Topic(session, keys, ros_type, graph.gid(token))
        self._liveliness = [session.liveliness().declare_token(token) for token in self.tokens]

    @property
    def wanted(self) -> bool:
        """Whether anyone subscribes to any of the topics (else a frame need not even be shown)."""
        return any(topic.wanted for topic in self._topics.values())

    def close(self) -> None:
        """The node gone from the graph: its tokens and publishers undeclared."""
        for token in self._liveliness:
            token.undeclare()
        self._liveliness = []
        for topic in self._topics.values():
            topic.close()


class Ros2Publisher(_Node):
    """A vehicle's node and its publishers; `frame(view)` publishes a frame."""

    def __init__(self, session: zenoh.Session, namespace: str, domain_id: int, home, sensor_seed: int = 0,
                 origin_enu_m: tuple[float, float, float] | None = None, clock: bool = True, node_id: int = 0):
        """namespace: fully qualified (graph.check_name); home: a sitl.geo.Home (the GNSS model's
        origin); origin_enu_m: the home in map (m, ENU; a fleet member's offset from the world's
        origin), None: map's origin is the home; clock: whether it publishes /clock (a fleet's
        members do not: the fleet's Ros2Clock does, once a world tick); node_id: as _Node's."""
        super().__init__(session, namespace, domain_id, [t for t in TOPICS if clock or t[0] != "clock"], node_id)
        self._builder = Builder(namespace, origin_enu_m)
        self._sensors = SensorSuite(SensorParams(seed=sensor_seed), home)
        self._gps_period_us = round(1e6 / self._sensors.params.gps.rate_hz)
        self._next_gps_us = 0
        self._last_t_us = -1

    def frame(self, sim) -> None:
        """Publishes the frame `sim` (a view of vehicle.Simulation) shows, topic by topic."""
        b, t_us = self._builder, sim.t_us
        if t_us <= self._last_t_us:  # a reset: the GNSS period starts again
            self._next_gps_us = 0
        self._last_t_us = t_us
        topics = self._topics
        clock = topics.get("clock")
        if clock is not None and clock.wanted:
            clock.put(b.clock(t_us))
        for what in ("tf", "odom", "pose", "motors"):
            if topics[what].wanted:
                topics[what].put(getattr(b, what)(sim))
        dt_s = sim.params.integration.dt_s
        if topics["imu"].wanted:
            s = self._sensors
            topics["imu"].put(b.imu(sim, s.accel.sample_mps2_frd(sim.specific_force_flu, dt_s),
                                    s.gyro.sample_radps_frd(sim.rates_radps_flu, dt_s),
                                    std_per_sample(s.params.accel.noise_density_mps2_rthz, dt_s) ** 2,
                                    std_per_sample(s.params.gyro.noise_density_radps_rthz, dt_s) ** 2))
        if t_us >= self._next_gps_us and topics["navsat"].wanted:
            self._next_gps_us = t_us + self._gps_period_us
            topics["navsat"].put(b.navsat(t_us, self._sensors.read_gps(sim, t_us)))
        if topics["battery"].wanted:
            message = b.battery(sim)
            if message is not None:
                topics["battery"].put(message)


class Ros2Clock(_Node):
    """A fleet's node publishing /clock: the world's time once a world tick (`tick`)."""

    def __init__(self, session: zenoh.Session, namespace: str, domain_id: int):
        super().__init__(session, namespace, domain_id, [t for t in TOPICS if t[0] == "clock"])
        self._builder = Builder(namespace)

    def tick(self, t_us: int) -> None:
        clock = self._topics["clock"]
        if clock.wanted:
            clock.put(self._builder.clock(t_us))


class _Topic:
    """One topic's two Zenoh publishers (rmw_zenoh key with attachment, bridge key), its sequence
    number and whether anyone subscribes to either key."""

    def __init__(self, session: zenoh.Session, keys: tuple[str, str], ros_type: str, gid: bytes):
        self.ros_type = ros_type
        self._gid = gid
        self._sequence = 0
        self._publishers = [session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
                            for key in keys]
        self._matching = [p.matching_status.matching for p in self._publishers]
        self._listeners = [self._listen(i) for i in range(len(self._publishers))]

    @property
    def wanted(self) -> bool:
        return any(self._matching)

    def put(self, message) -> None:
        data = serialize(message, self.ros_type)
        self._sequence += 1
        rmw, bridge = self._publishers
        try:
            if self._matching[0]:
                rmw.put(data, attachment=graph.attachment(self._sequence, time.time_ns(), self._gid))
            if self._matching[1]:
                bridge.put(data)
        except zenoh.ZError as e:
            log.warning("Zenoh put of %s failed: %s", self.ros_type, e)

    def close(self) -> None:
        for declared in (*self._listeners, *self._publishers):
            try:
                declared.undeclare()
            except zenoh.ZError:
                pass

    def _listen(self, i: int) -> zenoh.MatchingListener:
        def note(status: zenoh.MatchingStatus) -> None:
            self._matching[i] = status.matching
        return self._publishers[i].declare_matching_listener(note)
