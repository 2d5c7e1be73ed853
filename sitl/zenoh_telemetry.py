"""Telemetry fan-out over Zenoh: one vehicle's samples under <prefix>/<id>/ (docs/zenoh.md).

  <prefix>/<id>/state   every `every`-th frame (k % every == 0); queryable: the latest state sample
  <prefix>/<id>/motors  with each state sample
  <prefix>/<id>/wind    with each state sample
  <prefix>/<id>/events  on each event (reset, rejected command, STATUSTEXT, ...)
  <prefix>/<id>/params  at start and on every change; queryable: all parameters

Samples are JSON (Zenoh encoding application/json, schema in sitl.zenoh_samples). Publishing never
waits on the network: congestion control DROP, so a missing or slow subscriber changes nothing in
the lock-step loop. Nor does it cost the loop the JSON encoding (about 1 us per float in CPython,
some 60 floats a frame): the loop only queues a snapshot of the frame, and a worker thread builds,
encodes and puts the samples, in order, mostly while the loop waits for its driver's next command.
"""
from __future__ import annotations

import json
import logging
import queue
import threading

import zenoh

from .zenoh_samples import event_sample, motors_sample, params_sample, state_sample, wind_sample

DEFAULT_PREFIX = "quadsitl"
TOPICS = ("state", "motors", "wind", "events", "params")
QUERYABLE = ("state", "params")
MAX_BACKLOG = 4096
"""Items queued for the worker beyond which frames are dropped (counted in `dropped`)."""
_RESERVED = set("*$?#")
_STOP = None
_FRAME = "frame"
log = logging.getLogger(__name__)


def key_prefix(prefix: str, vehicle_id: str) -> str:
    """'<prefix>/<id>': the prefix one or more key chunks, the id exactly one, neither with
    wildcards or empty chunks. Raises ValueError naming the bad part."""
    _check_key_part("--zenoh-prefix", prefix, chunks_allowed=True)
    _check_key_part("vehicle id", vehicle_id, chunks_allowed=False)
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
        if every < 1:
            raise ValueError(f"--zenoh-every {every}: must be at least 1")
        base = key_prefix(prefix, vehicle_id)
        self.keys = {topic: f"{base}/{topic}" for topic in TOPICS}
        self.dropped = 0
        """Frames not published because the worker was MAX_BACKLOG items behind."""
        self._session = session
        self._id = vehicle_id
        self._every = every
        self._t_us = 0
        self._latest: dict[str, str | None] = dict.fromkeys(QUERYABLE)
        self._publishers = {
            topic: session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON,
                                             congestion_control=zenoh.CongestionControl.DROP)
            for topic, key in self.keys.items()}
        self._queryables = [session.declare_queryable(self.keys[topic], self._replier(topic))
                            for topic in QUERYABLE]
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._worker = threading.Thread(target=self._publish_queued, name="zenoh-telemetry", daemon=True)
        self._worker.start()

    # --- the Telemetry calls, on the SITL loop's thread ------------------------------------------

    def frame(self, sim) -> None:
        """State, motors and wind of t_k, when k is a multiple of `every`."""
        self._t_us = sim.t_us
        if sim.k % self._every:
            return
        if self._queue.qsize() >= MAX_BACKLOG:
            self.dropped += 1
            return
        self._queue.put((_FRAME, snapshot(sim)))

    def event(self, kind: str, text: str) -> None:
        self._queue.put(("events", event_sample(self._id, self._t_us, kind, text)))

    def params(self, values: dict[str, float]) -> None:
        self._queue.put(("params", params_sample(self._id, values)))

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
        while (item := self._queue.get()) is not _STOP:
            for topic, sample in self._samples(*item):
                payload = json.dumps(sample, separators=(",", ":"))
                if topic in self._latest:
                    self._latest[topic] = payload
                try:
                    self._publishers[topic].put(payload)
                except zenoh.ZError as e:
                    log.warning("Zenoh put on %s failed: %s", self.keys[topic], e)

    def _samples(self, topic: str, data) -> list[tuple[str, dict]]:
        """The samples of a queued item: a frame's frozen Simulation gives state, motors and wind."""
        if topic != _FRAME:
            return [(topic, data)]
        return [("state", state_sample(data, self._id)), ("motors", motors_sample(data, self._id)),
                ("wind", wind_sample(data, self._id))]

    def _replier(self, topic: str):
        """The queryable callback of topic (run on a Zenoh thread): the latest sample, if any."""
        key = self.keys[topic]

        def reply(query: zenoh.Query) -> None:
            payload = self._latest[topic]
            if payload is not None:
                query.reply(key, payload, encoding=zenoh.Encoding.APPLICATION_JSON)
        return reply
