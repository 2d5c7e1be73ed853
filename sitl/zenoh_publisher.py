"""`python -m sitl.zenoh_publisher`: the SITL's Zenoh publisher, a process of its own (docs/zenoh.md).

The SITL starts it (sitl.zenoh_telemetry) and feeds it records on its standard input
(sitl.zenoh_records). It owns the Zenoh session and does all that publishing costs: building the
samples, encoding them, putting them, answering queries. The lock-step loop pays a pickle and a
pipe write per frame and shares no interpreter lock with any of it. Keys of a vehicle, under
<prefix>/<id>/:

  state   each frame it is sent; queryable: the latest state
  motors  with each state sample
  wind    with each state sample
  events  on each event (reset, rejected command, STATUSTEXT, ...)
  params  at start and on every change; queryable: all parameters

Given --vehicle-id it publishes that one vehicle (record slot 0). Given --fleet K it publishes a
fleet (wire.fleet): each member's keys as above from its join record to its leave record, and
under <prefix>/fleet<K>/:

  state   the fleet sample of each world record: every member in the world frame; queryable
  events  each fleet event (collision, spawn, despawn, frozen, removed, missed)
  spawn, despawn, members   queryables: a query's JSON payload goes to the SITL as a request line
          on stdout, its answer record comes back as the reply; a payload that is not a JSON
          object, and a query the SITL does not answer within --answer-timeout-s, get an error
          reply from here. spawn and despawn answer only queries of their exact key, never a
          wildcard's (`<prefix>/**` must not spawn anything).

A frame nobody subscribes to is not even unpickled. With --ros2-namespace it also publishes every
frame of its vehicle as ROS 2 topics (sitl.ros2_publisher); with --fleet and --ros2, every member's
in its namespace, and the world's /clock. The publisher waits for a record, lets
more gather for BURST_WINDOW_S (QUIET_WINDOW_S while nobody subscribes to frames), then handles
them all in order. It runs at the lowest CPU priority unless told `--priority normal`
(PRIORITIES). On stdout it writes one line: "ready <how it joined Zenoh>" once the session is
open, or "error <message>" (then exits 2). At the end of its input it publishes what it has,
closes the session and exits 0. It ignores SIGINT: a Ctrl-C reaches the SITL, which then closes
its input.
"""
from __future__ import annotations

import argparse
import itertools
import logging
import os
import pickle
import select
import signal
import sys
import threading
import time

import orjson
import zenoh

from vehicle import Simulation, frames
from wire.fleet import FLEET_QUERIES, FLEET_TOPICS, fleet_id, fleet_key
from wire.ros2_graph import default_namespace
from wire.zenoh import FRAME_TOPICS, TOPICS, key

from .zenoh_records import request_line, split_records
from .zenoh_samples import (event_sample, fleet_event_sample, fleet_member, fleet_reply, fleet_sample, motors_sample,
                            params_sample, state_sample, wind_sample)
from .zenoh_session import PRIORITIES, add_session_arguments, deepen_tx_queue, describe, open_session, session_config

BUILDERS = {"state": state_sample, "motors": motors_sample, "wind": wind_sample}
BURST_WINDOW_S = 0.005
"""How long the publisher lets records gather before it handles them: Zenoh then sends a burst in
a few writes, a quarter of the CPU of one write a sample (the latency it adds is this)."""
QUIET_WINDOW_S = 0.05
"""The same while nobody subscribes to a frame topic: fewer wake-ups, and the state a `get`
answers is at most this much older than the loop's."""
ANSWER_TIMEOUT_S = 5.0
"""How long a forwarded query waits for the SITL's answer before it gets an error reply (Zenoh's
own query timeout is 10 s)."""
EXPIRY_PERIOD_S = 0.25
"""How often a fleet's publisher looks for queries past their time, also with no record coming."""
_CONGESTION = {True: zenoh.CongestionControl.DROP, False: zenoh.CongestionControl.BLOCK}
"""Frame samples are dropped where a link is congested; events and parameters wait (at most
Zenoh's wait_before_close, 5 s, for a stalled subscriber): only this process waits, never the loop."""
_JSON = zenoh.Encoding.APPLICATION_JSON
_READ_SIZE = 1 << 20
log = logging.getLogger("sitl.zenoh")


class VehiclePublisher:
    """One vehicle's keys on a session it does not own: its samples, its queryables."""

    def __init__(self, session: zenoh.Session, prefix: str, vehicle_id: str, ros2=None):
        """ros2: a sitl.ros2_publisher.Ros2Publisher on the same session, or None."""
        self.keys = {topic: key(prefix, vehicle_id, topic) for topic in TOPICS}
        self.vehicle_id = vehicle_id
        self._ros2 = ros2
        self._model: Simulation | None = None
        """A simulation with the parameters of the coming frames; frames are shown through it."""
        self._latest: tuple[Simulation, bytes] | None = None
        """The last frame: (model, body), replaced whole at each frame (Zenoh's threads read it)."""
        self._shown: tuple[bytes, Simulation] | None = None
        """The last frame unpickled: (body, its view)."""
        self._latest_params: bytes | None = None
        self._publishers = {
            topic: session.declare_publisher(key, encoding=_JSON, congestion_control=_CONGESTION[topic in FRAME_TOPICS])
            for topic, key in self.keys.items()}
        self._subscribed = dict.fromkeys(FRAME_TOPICS, False)
        """Whether anyone subscribes to each frame topic, kept up to date by Zenoh."""
        self._listeners = [self._track_matching(topic) for topic in FRAME_TOPICS]
        self._queryables = [session.declare_queryable(self.keys["state"], self._reply_state),
                            session.declare_queryable(self.keys["params"], self._reply_params)]

    def handle(self, kind: str, body: bytes) -> None:
        """One record of this vehicle: its kind ('model', 'frame', 'latest', 'event', 'params') and
        pickled body."""
        if kind in ("frame", "latest"):
            self.take_frame(body, publish=kind == "frame")
        elif kind == "model":
            self._model = Simulation(pickle.loads(body))
        elif kind == "event":
            t_us, what, text = pickle.loads(body)
            self._put("events", event_sample(self.vehicle_id, t_us, what, text))
        elif kind == "params":
            self._latest_params = self._put("params", params_sample(self.vehicle_id, pickle.loads(body)))

    @property
    def busy(self) -> bool:
        """Whether its frames are wanted now (a subscriber to a frame topic, or ROS 2)."""
        return self._ros2 is not None or any(self._subscribed.values())

    def take_frame(self, frame, publish: bool) -> None:
        """A frame of vehicle.Simulation.frame(), or its pickle (unpickled only if it is shown):
        the latest, and published on the frame topics wanted if `publish`."""
        self._latest = (self._model, frame)
        if publish:
            self._publish_latest()

    def latest_view(self) -> Simulation | None:
        """A simulation showing the last frame (None before the first); also on Zenoh's threads."""
        latest = self._latest
        if latest is None:
            return None
        model, frame = latest
        shown = self._shown
        if shown is None or shown[0] is not frame:
            shown = self._shown = (frame, model.showing(pickle.loads(frame) if isinstance(frame, bytes) else frame))
        return shown[1]

    def close(self) -> None:
        """Undeclares its keys (the session stays open)."""
        if self._ros2 is not None:
            self._ros2.close()
        for declared in (*self._listeners, *self._queryables, *self._publishers.values()):
            try:
                declared.undeclare()
            except zenoh.ZError:
                pass  # the session is closing

    def _publish_latest(self) -> None:
        topics = [topic for topic in FRAME_TOPICS if self._subscribed[topic]]
        ros2 = self._ros2 if self._ros2 is not None and self._ros2.wanted else None
        if topics or ros2:
            view = self.latest_view()
            for topic in topics:
                self._put(topic, BUILDERS[topic](view, self.vehicle_id))
            if ros2:
                ros2.frame(view)

    def _put(self, topic: str, sample: dict) -> bytes:
        return put(self._publishers[topic], sample)

    def _track_matching(self, topic: str) -> zenoh.MatchingListener:
        return track_matching(self._publishers[topic], lambda matching: self._subscribed.__setitem__(topic, matching))

    def _reply_state(self, query: zenoh.Query) -> None:
        """The state queryable (run on a Zenoh thread): the last frame, encoded now."""
        view = self.latest_view()
        if view is not None:
            query.reply(self.keys["state"], encode(state_sample(view, self.vehicle_id)), encoding=_JSON)

    def _reply_params(self, query: zenoh.Query) -> None:
        payload = self._latest_params
        if payload is not None:
            query.reply(self.keys["params"], payload, encoding=_JSON)


class FleetPublisher:
    """A fleet's keys (wire.fleet) and its members' (VehiclePublisher each) on a session it does not
    own; forwards the fleet's queries to the SITL through `requests_fd` (non-blocking)."""

    def __init__(self, session: zenoh.Session, prefix: str, instance: int, requests_fd: int,
                 answer_timeout_s: float = ANSWER_TIMEOUT_S, ros2_domain_id: int | None = None):
        """ros2_domain_id: also every member's ROS 2 topics in that domain (its namespace
        /PREFIX/vehicle<id>, map the world frame) and the world's /clock (node /PREFIX/fleet<K>);
        None: no ROS 2."""
        self.fleet_id = fleet_id(instance)
        self.keys = {name: fleet_key(prefix, instance, name) for name in (*FLEET_TOPICS, *FLEET_QUERIES)}
        self._session = session
        self._prefix = prefix
        self._requests_fd = requests_fd
        self._answer_timeout_s = answer_timeout_s
        self._members: dict[int, VehiclePublisher] = {}
        self._by_id: dict[str, tuple[VehiclePublisher, tuple[float, float, float]]] = {}
        """Each member by its vehicle id: (its publisher, its offset, m NED)."""
        self._world: bytes | None = None
        """The last world record's body, pickled (t_us, [(vehicle id, missed, frozen), ...])."""
        self._lock = threading.Lock()
        self._pending: dict[int, tuple[zenoh.Query, str, float]] = {}
        """Forwarded queries waiting for an answer: request id -> (query, its key, deadline)."""
        self._ids = itertools.count(1)
        self._publishers = {topic: session.declare_publisher(self.keys[topic], encoding=_JSON,
                                                             congestion_control=_CONGESTION[topic == "state"])
                            for topic in FLEET_TOPICS}
        self._state_subscribed = False
        self._listener = track_matching(self._publishers["state"], self._note_state_matching)
        self._queryables = [session.declare_queryable(self.keys["state"], self._reply_state)]
        self._queryables += [session.declare_queryable(self.keys[name], lambda q, name=name: self._forward(name, q))
                             for name in FLEET_QUERIES]
        self._ros2_domain_id = ros2_domain_id
        self._clock = None
        self._next_node_id = 0
        """The entity id of the next ROS 2 node on the session (ids are unique within one)."""
        if ros2_domain_id is not None:
            from .ros2_publisher import Ros2Clock

            self._clock = Ros2Clock(session, default_namespace(prefix, self.fleet_id), ros2_domain_id)
            self._next_node_id = self._clock.next_id

    def handle(self, kind: str, slot: int, body: bytes) -> None:
        """One record of the fleet or of the member in `slot`."""
        if kind == "world":
            self._world = body
            if self._state_subscribed:
                put(self._publishers["state"], self._sample())
            if self._clock is not None and self._clock.wanted:
                self._clock.tick(pickle.loads(body)[0])
        elif kind == "fleet_event":
            t_us, what, text, ids = pickle.loads(body)
            put(self._publishers["events"], fleet_event_sample(self.fleet_id, t_us, what, text, ids))
        elif kind == "answer":
            self._answer(*pickle.loads(body))
        elif kind == "frames":
            for member_slot, latest_only, frame in pickle.loads(body):
                if member_slot in self._members:
                    self._members[member_slot].take_frame(frame, publish=not latest_only)
        elif kind == "join":
            vehicle_id, offset_ned_m, home = pickle.loads(body)
            member = self._members[slot] = VehiclePublisher(self._session, self._prefix, vehicle_id,
                                                            self._ros2(vehicle_id, offset_ned_m, home, slot))
            self._by_id[vehicle_id] = (member, offset_ned_m)
        elif kind == "leave":
            member = self._members.pop(slot, None)
            if member is not None:
                del self._by_id[member.vehicle_id]
                member.close()
        elif slot in self._members:
            self._members[slot].handle(kind, body)

    def _ros2(self, vehicle_id: str, offset_ned_m, home, slot: int):
        """A joining member's ROS 2 node (without /clock), None without ROS 2; home: its (lat, lon,
        alt) for the GNSS model; its IMU and GNSS models seeded with its slot (the members' spawn
        order: 0 for the first, as a vehicle alone), so that no two members draw the same noise."""
        if self._ros2_domain_id is None:
            return None
        from .geo import Home
        from .ros2_publisher import Ros2Publisher

        node = Ros2Publisher(self._session, default_namespace(self._prefix, f"vehicle{vehicle_id}"),
                             self._ros2_domain_id, Home(*home), sensor_seed=slot,
                             origin_enu_m=frames.ned_to_enu(offset_ned_m), clock=False, node_id=self._next_node_id)
        self._next_node_id = node.next_id
        return node

    @property
    def busy(self) -> bool:
        """Whether frames are wanted now (a subscriber to the fleet's state or a member's frames)."""
        return self._state_subscribed or any(member.busy for member in self._members.values())

    def expire(self, now_s: float, why: str | None = None) -> None:
        """An error reply (`why`, by default that the SITL did not answer in time) to every
        forwarded query past its deadline (monotonic time)."""
        with self._lock:
            late = [request for request, (_, _, deadline) in self._pending.items() if deadline <= now_s]
            queries = [self._pending.pop(request) for request in late]
        for query, key_expr, _ in queries:
            self._reply(query, key_expr, {"error": why or f"no answer from the SITL within {self._answer_timeout_s:g} s"})

    def close(self) -> None:
        """Error replies to the queries still waiting; undeclares the members' keys and the fleet's."""
        self.expire(float("inf"), "the SITL stopped")
        for member in self._members.values():
            member.close()
        if self._clock is not None:
            self._clock.close()
        for declared in (self._listener, *self._queryables, *self._publishers.values()):
            try:
                declared.undeclare()
            except zenoh.ZError:
                pass

    def _sample(self) -> dict:
        t_us, members = pickle.loads(self._world)
        entries = []
        for vehicle_id, missed, frozen in members:
            member, offset_ned_m = self._by_id.get(vehicle_id, (None, None))
            view = member.latest_view() if member is not None else None
            entries.append(fleet_member(view, vehicle_id, offset_ned_m, missed, frozen))
        return fleet_sample(self.fleet_id, t_us, entries)

    def _note_state_matching(self, matching: bool) -> None:
        self._state_subscribed = matching

    def _reply_state(self, query: zenoh.Query) -> None:
        if self._world is not None:
            query.reply(self.keys["state"], encode(self._sample()), encoding=_JSON)

    def _forward(self, name: str, query: zenoh.Query) -> None:
        """A query of spawn, despawn or members (on a Zenoh thread): its payload checked, then a
        request line to the SITL; what goes wrong here is answered here."""
        key_expr = self.keys[name]
        if name != "members" and str(query.key_expr) != key_expr:
            return  # a wildcard's query: not for the queryables that change the fleet
        try:
            payload = orjson.loads(query.payload.to_bytes()) if query.payload is not None else {}
        except orjson.JSONDecodeError:
            return self._reply(query, key_expr, {"error": f"the payload of a {name} query is not JSON"})
        if not isinstance(payload, dict):
            return self._reply(query, key_expr, {"error": f"the payload of a {name} query is not a JSON object"})
        with self._lock:
            request = next(self._ids)
            try:
                line = request_line(request, name, payload)
                written = os.write(self._requests_fd, line)
            except ValueError as e:
                return self._reply(query, key_expr, {"error": str(e)})
            except BlockingIOError:
                return self._reply(query, key_expr, {"error": "the SITL is not taking requests now"})
            except OSError:
                return self._reply(query, key_expr, {"error": "the SITL is gone"})
            assert written == len(line)  # at most PIPE_BUF bytes: whole or not at all
            self._pending[request] = (query, key_expr, time.monotonic() + self._answer_timeout_s)

    def _answer(self, request: int, reply: dict) -> None:
        with self._lock:
            waiting = self._pending.pop(request, None)
        if waiting is not None:
            query, key_expr, _ = waiting
            self._reply(query, key_expr, reply)

    def _reply(self, query: zenoh.Query, key_expr: str, reply: dict) -> None:
        """The reply to a query: an error reply if `reply` has "error", else an ok one."""
        try:
            payload = encode(fleet_reply(self.fleet_id, reply))
        except TypeError as e:  # orjson's: a value JSON has no form for
            reply = {"error": f"the SITL's answer is not JSON: {e}"}
            payload = encode(fleet_reply(self.fleet_id, reply))
        try:
            if "error" in reply:
                query.reply_err(payload, encoding=_JSON)
            else:
                query.reply(key_expr, payload, encoding=_JSON)
            query.drop()
        except zenoh.ZError as e:
            log.warning("Zenoh reply on %s failed: %s", key_expr, e)


class Publisher:
    """Handles records on an open Zenoh session, which it owns and closes: one vehicle's (slot 0)
    or, given a FleetPublisher, a fleet's."""

    def __init__(self, session: zenoh.Session, vehicle: VehiclePublisher | None = None,
                 fleet: FleetPublisher | None = None):
        self._session = session
        self._vehicle = vehicle
        self._fleet = fleet

    def handle(self, kind: str, body: bytes, slot: int = 0) -> None:
        """One record: its kind ('model', 'frame', ..., sitl.zenoh_records), pickled body and slot."""
        if self._fleet is not None:
            self._fleet.handle(kind, slot, body)
        elif slot == 0:
            self._vehicle.handle(kind, body)

    @property
    def window_s(self) -> float:
        """How long to let records gather now (BURST_WINDOW_S, or QUIET_WINDOW_S while no frame is wanted)."""
        part = self._fleet if self._fleet is not None else self._vehicle
        return BURST_WINDOW_S if part.busy else QUIET_WINDOW_S

    @property
    def wait_s(self) -> float | None:
        """How long to wait for input at most (a fleet's queries expire meanwhile), None: forever."""
        return EXPIRY_PERIOD_S if self._fleet is not None else None

    def expire(self) -> None:
        if self._fleet is not None:
            self._fleet.expire(time.monotonic())

    def close(self) -> None:
        for part in (self._vehicle, self._fleet):
            if part is not None:
                part.close()
        if not self._session.is_closed():
            self._session.close()


def put(publisher: zenoh.Publisher, sample: dict) -> bytes:
    """Puts the sample's JSON; returns it. A failed put is a warning, never an exception."""
    payload = encode(sample)
    try:
        publisher.put(payload)
    except zenoh.ZError as e:
        log.warning("Zenoh put on %s failed: %s", publisher.key_expr, e)
    return payload


def track_matching(publisher: zenoh.Publisher, note) -> zenoh.MatchingListener:
    """Calls note(matching) now and whenever the publisher gains its first or loses its last subscriber."""
    listener = publisher.declare_matching_listener(lambda status: note(status.matching))
    note(publisher.matching_status.matching)
    return listener


def encode(sample: dict) -> bytes:
    """Compact JSON, UTF-8, floats as their shortest round-trip decimal (full double precision)."""
    return orjson.dumps(sample)


def serve(publisher: Publisher, fd: int) -> None:
    """Handles the records read from `fd` in bursts, until its end."""
    os.set_blocking(fd, False)
    pending = bytearray()
    while True:
        readable, _, _ = select.select([fd], [], [], publisher.wait_s)
        publisher.expire()
        if not readable:
            continue
        time.sleep(publisher.window_s)
        ended = _read_available(fd, pending)
        for kind, slot, body in split_records(pending):
            publisher.handle(kind, body, slot)
        if ended:
            return


def _read_available(fd: int, into: bytearray) -> bool:
    """Appends what can be read now; True at the end of the input."""
    while True:
        try:
            chunk = os.read(fd, _READ_SIZE)
        except BlockingIOError:
            return False
        if not chunk:
            return True
        into += chunk


def lower_priority() -> None:
    """Run on CPU time nobody else wants: Linux's SCHED_IDLE class (a normal process preempts it
    at once), elsewhere the lowest nice value. Its threads, Zenoh's included, inherit it."""
    if hasattr(os, "SCHED_IDLE"):
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    else:
        os.nice(19)


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parser = argparse.ArgumentParser(prog="python -m sitl.zenoh_publisher", description=__doc__.split("\n")[0])
    add_session_arguments(parser)
    parser.add_argument("--zenoh-prefix", required=True)
    whose = parser.add_mutually_exclusive_group(required=True)
    whose.add_argument("--vehicle-id", help="publish this one vehicle")
    whose.add_argument("--fleet", type=int, metavar="K", help="publish the fleet of first instance K")
    parser.add_argument("--answer-timeout-s", type=float, default=ANSWER_TIMEOUT_S)
    parser.add_argument("--priority", choices=PRIORITIES, default="idle")
    parser.add_argument("--ros2-namespace", help="publish the ROS 2 topics in this namespace (docs/ros2.md)")
    parser.add_argument("--ros2-domain-id", type=int, default=0)
    parser.add_argument("--ros2", action="store_true", help="with --fleet: every member's ROS 2 topics too")
    parser.add_argument("--home", default="47.397742,8.545594,488.0", help="LAT,LON,ALT of the GNSS model")
    args = parser.parse_args(argv)
    if args.priority == "idle":
        lower_priority()
    logging.basicConfig(format="quadsitl %(levelname)s: %(message)s")
    try:
        config = session_config(args, serves=True)
        deepen_tx_queue(config)
        session = open_session(config)
    except ValueError as e:
        print(f"error {e}", flush=True)
        return 2
    if args.fleet is not None:
        os.set_blocking(sys.stdout.fileno(), False)
        publisher = Publisher(session, fleet=FleetPublisher(session, args.zenoh_prefix, args.fleet,
                                                            sys.stdout.fileno(), args.answer_timeout_s,
                                                            args.ros2_domain_id if args.ros2 else None))
    else:
        ros2 = None
        if args.ros2_namespace:
            from .geo import Home
            from .ros2_publisher import Ros2Publisher

            ros2 = Ros2Publisher(session, args.ros2_namespace, args.ros2_domain_id,
                                 Home(*map(float, args.home.split(","))))
        publisher = Publisher(session, vehicle=VehiclePublisher(session, args.zenoh_prefix, args.vehicle_id, ros2))
    os.write(sys.stdout.fileno(), f"ready {describe(config)}\n".encode())
    try:
        serve(publisher, sys.stdin.fileno())
    finally:
        publisher.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
