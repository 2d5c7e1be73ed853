"""`python -m sitl.zenoh_publisher`: the SITL's Zenoh publisher, a process of its own (docs/zenoh.md).

The SITL starts it (sitl.zenoh_telemetry) and feeds it records on its standard input. It owns
the Zenoh session and does all that publishing costs: building the samples, encoding them,
putting them, answering queries. The lock-step loop pays a pickle and a pipe write per frame and
shares no interpreter lock with any of it. Keys under <prefix>/<id>/:

  state   each frame it is sent; queryable: the latest state
  motors  with each state sample
  wind    with each state sample
  events  on each event (reset, rejected command, STATUSTEXT, ...)
  params  at start and on every change; queryable: all parameters

Samples are JSON (Zenoh encoding application/json, schema in sitl.zenoh_samples), encoded with
orjson (the standard json module takes 40 us for a state sample, orjson 1 us). Frame samples go
with congestion control DROP: a slow network or subscriber loses samples, it never holds the
publisher up; events and parameters with BLOCK (they are few, and must not be lost). A frame
topic nobody subscribes to is not built at all (Zenoh's matching status).

Records on stdin (`record` writes one): a header (the body's length, 4 bytes little-endian; the
kind's letter) and the body, a pickle of
  m  model    the vehicle.Params of the frames that follow
  f  frame    a frame of vehicle.Simulation.frame() (not even unpickled while nobody subscribes)
  e  event    (t_us, kind, text)
  p  params   {name: value}
With --ros2-namespace it also publishes every frame as ROS 2 topics (sitl.ros2_publisher).
The publisher waits for a record, lets more gather for BURST_WINDOW_S (QUIET_WINDOW_S while
nobody subscribes to frames), then handles them all in order. It runs at the lowest CPU priority
unless told `--priority normal` (PRIORITIES). On stdout it writes one line: "ready <how it
joined Zenoh>" once the session is open, or "error <message>" (then exits 2). At the end of its
input it publishes what it has, closes the session and exits 0. It ignores SIGINT: a Ctrl-C
reaches the SITL, which then closes its input.
"""
from __future__ import annotations

import argparse
import logging
import os
import pickle
import select
import signal
import struct
import sys
import time

import orjson
import zenoh

from vehicle import Simulation
from wire.zenoh import FRAME_TOPICS, TOPICS, key

from .zenoh_samples import event_sample, motors_sample, params_sample, state_sample, wind_sample
from .zenoh_session import PRIORITIES, add_session_arguments, deepen_tx_queue, describe, open_session, session_config

BUILDERS = {"state": state_sample, "motors": motors_sample, "wind": wind_sample}
HEADER = struct.Struct("<IB")
"""A record's header: its body's length, its kind's letter."""
_LETTERS = {"model": ord("m"), "frame": ord("f"), "event": ord("e"), "params": ord("p")}
_KINDS = {letter: kind for kind, letter in _LETTERS.items()}
BURST_WINDOW_S = 0.005
"""How long the publisher lets records gather before it handles them: Zenoh then sends a burst in
a few writes, a quarter of the CPU of one write a sample (the latency it adds is this)."""
QUIET_WINDOW_S = 0.05
"""The same while nobody subscribes to a frame topic: fewer wake-ups, and the state a `get`
answers is at most this much older than the loop's."""
_CONGESTION = {True: zenoh.CongestionControl.DROP, False: zenoh.CongestionControl.BLOCK}
"""Frame samples are dropped where a link is congested; events and parameters wait (at most
Zenoh's wait_before_close, 5 s, for a stalled subscriber): only this process waits, never the loop."""
_READ_SIZE = 1 << 20
log = logging.getLogger("sitl.zenoh")


class Publisher:
    """Handles records on an open Zenoh session, which it owns and closes."""

    def __init__(self, session: zenoh.Session, prefix: str, vehicle_id: str, ros2=None):
        """ros2: a sitl.ros2_publisher.Ros2Publisher on the same session, or None."""
        self.keys = {topic: key(prefix, vehicle_id, topic) for topic in TOPICS}
        self._ros2 = ros2
        self._session = session
        self._id = vehicle_id
        self._model: Simulation | None = None
        """A simulation with the parameters of the coming frames; frames are shown through it."""
        self._latest: tuple[Simulation, bytes] | None = None
        """The last frame: (model, body), replaced whole at each frame (Zenoh's threads read it)."""
        self._latest_params: bytes | None = None
        self._publishers = {
            topic: session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON,
                                             congestion_control=_CONGESTION[topic in FRAME_TOPICS])
            for topic, key in self.keys.items()}
        self._subscribed = dict.fromkeys(FRAME_TOPICS, False)
        """Whether anyone subscribes to each frame topic, kept up to date by Zenoh."""
        self._listeners = [self._track_matching(topic) for topic in FRAME_TOPICS]
        self._queryables = [session.declare_queryable(self.keys["state"], self._reply_state),
                            session.declare_queryable(self.keys["params"], self._reply_params)]

    def handle(self, kind: str, body: bytes) -> None:
        """One record: its kind ('model', 'frame', 'event', 'params') and pickled body."""
        if kind == "frame":
            self._frame(body)
        elif kind == "model":
            self._model = Simulation(pickle.loads(body))
        elif kind == "event":
            t_us, what, text = pickle.loads(body)
            self._put("events", event_sample(self._id, t_us, what, text))
        elif kind == "params":
            self._latest_params = self._put("params", params_sample(self._id, pickle.loads(body)))

    @property
    def window_s(self) -> float:
        """How long to let records gather now (BURST_WINDOW_S, or QUIET_WINDOW_S without ROS 2)."""
        return BURST_WINDOW_S if self._ros2 is not None or any(self._subscribed.values()) else QUIET_WINDOW_S

    def close(self) -> None:
        if self._ros2 is not None:
            self._ros2.close()
        if not self._session.is_closed():
            self._session.close()

    def _frame(self, body: bytes) -> None:
        self._latest = (self._model, body)
        topics = [topic for topic in FRAME_TOPICS if self._subscribed[topic]]
        ros2 = self._ros2 if self._ros2 is not None and self._ros2.wanted else None
        if topics or ros2:
            view = self._model.showing(pickle.loads(body))
            for topic in topics:
                self._put(topic, BUILDERS[topic](view, self._id))
            if ros2:
                ros2.frame(view)

    def _put(self, topic: str, sample: dict) -> bytes:
        payload = encode(sample)
        try:
            self._publishers[topic].put(payload)
        except zenoh.ZError as e:
            log.warning("Zenoh put on %s failed: %s", self.keys[topic], e)
        return payload

    def _track_matching(self, topic: str) -> zenoh.MatchingListener:
        publisher = self._publishers[topic]

        def note(status: zenoh.MatchingStatus) -> None:
            self._subscribed[topic] = status.matching
        listener = publisher.declare_matching_listener(note)
        self._subscribed[topic] = publisher.matching_status.matching
        return listener

    def _reply_state(self, query: zenoh.Query) -> None:
        """The state queryable (run on a Zenoh thread): the last frame, encoded now."""
        latest = self._latest
        if latest is not None:
            model, body = latest
            view = model.showing(pickle.loads(body))
            query.reply(self.keys["state"], encode(state_sample(view, self._id)),
                        encoding=zenoh.Encoding.APPLICATION_JSON)

    def _reply_params(self, query: zenoh.Query) -> None:
        payload = self._latest_params
        if payload is not None:
            query.reply(self.keys["params"], payload, encoding=zenoh.Encoding.APPLICATION_JSON)


def record(kind: str, body) -> bytes:
    """The bytes of one record of `kind` ('model', 'frame', 'event', 'params') with `body`."""
    payload = pickle.dumps(body, pickle.HIGHEST_PROTOCOL)
    return HEADER.pack(len(payload), _LETTERS[kind]) + payload


def encode(sample: dict) -> bytes:
    """Compact JSON, UTF-8, floats as their shortest round-trip decimal (full double precision)."""
    return orjson.dumps(sample)


def serve(publisher: Publisher, fd: int) -> None:
    """Handles the records read from `fd` in bursts, until its end."""
    os.set_blocking(fd, False)
    pending = bytearray()
    while True:
        select.select([fd], [], [])
        time.sleep(publisher.window_s)
        ended = _read_available(fd, pending)
        used = 0
        while len(pending) - used >= HEADER.size:
            size, letter = HEADER.unpack_from(pending, used)
            end = used + HEADER.size + size
            if end > len(pending):
                break
            publisher.handle(_KINDS[letter], bytes(pending[used + HEADER.size:end]))
            used = end
        del pending[:used]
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
    parser.add_argument("--vehicle-id", required=True)
    parser.add_argument("--priority", choices=PRIORITIES, default="idle")
    parser.add_argument("--ros2-namespace", help="publish the ROS 2 topics in this namespace (docs/ros2.md)")
    parser.add_argument("--ros2-domain-id", type=int, default=0)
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
    ros2 = None
    if args.ros2_namespace:
        from .geo import Home
        from .ros2_publisher import Ros2Publisher

        ros2 = Ros2Publisher(session, args.ros2_namespace, args.ros2_domain_id,
                             Home(*map(float, args.home.split(","))))
    publisher = Publisher(session, args.zenoh_prefix, args.vehicle_id, ros2)
    print(f"ready {describe(config)}", flush=True)
    try:
        serve(publisher, sys.stdin.fileno())
    finally:
        publisher.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
