"""Telemetry fan-out over Zenoh: one vehicle's samples under <prefix>/<id>/ (README.md).

  <prefix>/<id>/state   every `every`-th frame (k % every == 0); queryable: the latest state
  <prefix>/<id>/motors  with each state sample
  <prefix>/<id>/wind    with each state sample
  <prefix>/<id>/events  on each event (reset, rejected command, STATUSTEXT, ...)
  <prefix>/<id>/params  at start and on every change; queryable: all parameters

Samples are JSON (Zenoh encoding application/json, schema in sitl.zenoh_samples). Publishing never
waits on the network: congestion control DROP, so a missing or slow subscriber changes nothing in
the lock-step loop. Nor does JSON slow the loop more than it must: the loop only takes a snapshot
of the frame (a few microseconds); a worker thread builds, encodes (orjson: the standard json
module takes 40 us for a state sample, orjson 1 us) and puts the samples in order, in bursts,
mostly while the loop waits for its driver; and a frame topic nobody subscribes to is not built
at all (Zenoh's matching status). README.md gives the measured cost.
"""
from __future__ import annotations

import logging
import queue
import threading
import time

import orjson
import zenoh

from .zenoh_samples import event_sample, motors_sample, params_sample, state_sample, wind_sample

DEFAULT_PREFIX = "quadsitl"
TOPICS = ("state", "motors", "wind", "events", "params")
FRAME_TOPICS = ("state", "motors", "wind")
_BUILDERS = {"state": state_sample, "motors": motors_sample, "wind": wind_sample}
BURST_WINDOW_S = 0.005
"""How long the worker lets samples gather before it publishes them: Zenoh then sends a burst in
a few writes, which costs a quarter of the CPU of one write a sample (the latency it adds is this)."""
MAX_BACKLOG = 4096
"""Items queued for the worker beyond which frames are dropped (counted in `dropped`)."""
_RESERVED = set("*$?#")
_STOP = None
log = logging.getLogger(__name__)


def key_prefix(prefix: str, vehicle_id: str, every: int = 1) -> str:
    """'<prefix>/<id>', checked with `every`: the prefix one or more key chunks, the id exactly
    one, neither with wildcards or empty chunks; every >= 1. Raises ValueError naming the bad part."""
    _check_key_part("--zenoh-prefix", prefix, chunks_allowed=True)
    _check_key_part("vehicle id", vehicle_id, chunks_allowed=False)
    if every < 1:
        raise ValueError(f"--zenoh-every {every}: must be at least 1")
    return f"{prefix}/{vehicle_id}"


def _check_key_part(what: str, value: str, chunks_allowed: bool) -> None:
    chunks = value.split("/")
    if len(chunks) > 1 and not chunks_allowed:
        raise ValueError(f"{what} {value!r}: must not contain '/'")
    if any(not chunk or _RESERVED & set(chunk) for chunk in chunks):
        raise ValueError(f"{what} {value!r}: must be non-empty key chunks without '*', '$', '?' or '#'")


def snapshot(sim):
    """A view of `sim` frozen at t_k, to build its samples from later, on the worker thread: shallow
    copies of the Simulation and of its WindField (their attribute dicts copied, 4x faster than
    copy.copy). Valid because both replace their state tuples at each step and never mutate them
    (tests/test_zenoh_telemetry.py checks it)."""
    frozen = _shallow_copy(sim)
    frozen.wind = _shallow_copy(sim.wind)
    return frozen


def _shallow_copy(obj):
    clone = object.__new__(type(obj))
    clone.__dict__.update(obj.__dict__)
    return clone


class ZenohTelemetry:
    """A sitl.telemetry.Telemetry publishing on an open Zenoh session, which it owns and closes."""

    def __init__(self, session: zenoh.Session, prefix: str = DEFAULT_PREFIX, vehicle_id: str = "1",
                 every: int = 1):
        base = key_prefix(prefix, vehicle_id, every)
        self.keys = {topic: f"{base}/{topic}" for topic in TOPICS}
        self.dropped = 0
        """Frames not published because the worker was MAX_BACKLOG items behind."""
        self._session = session
        self._id = vehicle_id
        self._every = every
        self._t_us = 0
        self._latest_frame = None
        """The snapshot of the last frame published (or skipped for want of subscribers)."""
        self._latest_params: bytes | None = None
        self._publishers = {
            topic: session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON,
                                             congestion_control=zenoh.CongestionControl.DROP)
            for topic, key in self.keys.items()}
        self._subscribed = dict.fromkeys(FRAME_TOPICS, False)
        """Whether anyone subscribes to each frame topic, kept up to date by Zenoh."""
        self._listeners = [self._track_matching(topic) for topic in FRAME_TOPICS]
        self._queryables = [session.declare_queryable(self.keys["state"], self._reply_state),
                            session.declare_queryable(self.keys["params"], self._reply_params)]
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._worker = threading.Thread(target=self._publish_queued, name="zenoh-telemetry", daemon=True)
        self._worker.start()

    # --- the Telemetry calls, on the SITL loop's thread ------------------------------------------

    def frame(self, sim) -> None:
        """State, motors and wind of t_k, when k is a multiple of `every`."""
        self._t_us = sim.t_us
        if sim.k % self._every:
            return
        self._latest_frame = frozen = snapshot(sim)
        topics = [topic for topic in FRAME_TOPICS if self._subscribed[topic]]
        if not topics:
            return
        if self._queue.qsize() >= MAX_BACKLOG:
            self.dropped += 1
            return
        self._queue.put((topics, frozen))

    def event(self, kind: str, text: str) -> None:
        self._queue.put((["events"], event_sample(self._id, self._t_us, kind, text)))

    def params(self, values: dict[str, float]) -> None:
        self._queue.put((["params"], params_sample(self._id, values)))

    def close(self) -> None:
        """Publishes what is queued, then undeclares everything and closes the session; a second
        call does nothing."""
        if self._worker.is_alive():
            self._queue.put(_STOP)
            self._worker.join(timeout=10.0)
        if not self._session.is_closed():
            self._session.close()

    # --- the worker thread and Zenoh's threads -------------------------------------------------

    def _publish_queued(self) -> None:
        """Waits for an item, lets more gather for BURST_WINDOW_S, publishes them all, in order;
        until _STOP."""
        while True:
            burst = [self._queue.get()]
            time.sleep(BURST_WINDOW_S)
            while not self._queue.empty():
                burst.append(self._queue.get_nowait())
            for item in burst:
                if item is _STOP:
                    return
                self._publish(*item)

    def _publish(self, topics: list[str], data) -> None:
        """data: a frame's snapshot (the samples of `topics` are built from it) or a ready sample."""
        for topic in topics:
            payload = _encode(_BUILDERS[topic](data, self._id) if topic in _BUILDERS else data)
            if topic == "params":
                self._latest_params = payload
            try:
                self._publishers[topic].put(payload)
            except zenoh.ZError as e:
                log.warning("Zenoh put on %s failed: %s", self.keys[topic], e)

    def _track_matching(self, topic: str) -> zenoh.MatchingListener:
        publisher = self._publishers[topic]

        def note(status: zenoh.MatchingStatus) -> None:
            self._subscribed[topic] = status.matching
        listener = publisher.declare_matching_listener(note)
        self._subscribed[topic] = publisher.matching_status.matching
        return listener

    def _reply_state(self, query: zenoh.Query) -> None:
        """The state queryable (run on a Zenoh thread): the last frame, encoded now."""
        frozen = self._latest_frame
        if frozen is not None:
            query.reply(self.keys["state"], _encode(state_sample(frozen, self._id)),
                        encoding=zenoh.Encoding.APPLICATION_JSON)

    def _reply_params(self, query: zenoh.Query) -> None:
        payload = self._latest_params
        if payload is not None:
            query.reply(self.keys["params"], payload, encoding=zenoh.Encoding.APPLICATION_JSON)


def _encode(sample: dict) -> bytes:
    """Compact JSON, UTF-8, floats as their shortest round-trip decimal (full double precision)."""
    return orjson.dumps(sample)
