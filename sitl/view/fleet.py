"""What the page shows of every vehicle, kept between Zenoh's callbacks and the server's pushes.

Per vehicle: its latest state, motors and wind samples; a history of each for the trail and the
strip charts, one point every HISTORY_STEP_S of sim time (so a SITL stepped at 30x real time or at 0.1x
gives the same curves), at most HISTORY_POINTS of them; its reference path when a scenario
publishes one; its real-time factor (sim seconds per wall second, over RTF_WINDOW_S of wall
time); the wall time since its last sample (stale beyond STALE_S); its marks: the events of
MARK_KINDS (a fault's start, end or clearing, a collision, the vehicle held), at most MAX_MARKS,
each at its sim time. A sample whose t_us goes back (a reset) starts the history and the marks
afresh (a new epoch; marks of a time not after the new one's first sample that came after the old
epoch's last frame, or behind its frames (of a time before its latest: Zenoh delivers each key
in its own bursts, so the old flight's last frames may come after the new flight's first events),
are the new flight's: its faults at t = 0 are reported before its first frame). A fleet's collision event (`<prefix>/fleet<K>/events`) marks each vehicle it names, once
per collision however many keys report it. Malformed samples are counted, with the last reason.
Every method is thread-safe and holds the lock only to copy.

Limits (docs/sitl.md, "Limits and trust"): at most MAX_VEHICLES vehicles (a new one takes the place
of the one silent longest if that one is stale, else it is refused and counted); samples are
checked, sizes included, by samples.parse; with `trusted` ids given, every other vehicle id is
refused and counted.
"""
from __future__ import annotations

import itertools
import math
import threading
import time
from collections import deque

from ..watch import STALE_S
from . import samples

HISTORY_STEP_S = 0.05
"""Sim time between two history points: 20 points per sim second."""
HISTORY_POINTS = 2400
"""History kept per vehicle: 120 s of sim time."""
RTF_WINDOW_S = 1.0
"""Wall time over which the real-time factor is measured; a vehicle silent that long is at 0."""
MAX_VEHICLES = 64
"""Vehicles shown at most."""
MAX_MARKS = 200
"""Marks kept per vehicle (the latest)."""
MARK_KINDS = ("fault", "collision", "held")
"""The event kinds shown as marks (docs/zenoh.md: a fault's start, end or clearing; a collision;
the vehicle held, its state no longer finite)."""


HISTORY_TOPICS = ("state", "motors", "wind")


def _point(topic: str, sample: dict, t_s: float) -> dict:
    """A history point: t (sim s) and what the charts and the trail draw of that topic."""
    if topic == "state":
        return {"t": t_s, "pos": sample["pos_enu_m"], "euler": sample["euler_rad_enu"]}
    if topic == "motors":
        return {"t": t_s, "volts": sample["volts_v"], "rotors": sample["rotor_radps"]}
    return {"t": t_s, "force": sample["force_enu_n"]}


class Vehicle:
    """One vehicle's picture (Fleet's lock guards it). Each topic has its own history: Zenoh
    delivers the keys' samples in bursts, not frame by frame in turn, so they are not paired."""

    def __init__(self, now: float):
        self.latest: dict[str, dict] = {}
        self.seen_s = now
        self.epoch = 0
        self.history = {topic: deque(maxlen=HISTORY_POINTS) for topic in HISTORY_TOPICS}
        """topic -> deque of (sequence number, point)."""
        self.last_t_s = dict.fromkeys(HISTORY_TOPICS, -math.inf)
        """topic -> sim time of its latest sample in this epoch."""
        self.anchor: tuple[float, float] | None = None
        """(wall s, sim s) where the current real-time factor window began."""
        self.rtf: float | None = None
        self.reference: dict | None = None
        self.reference_version = 0
        self.marks: deque = deque(maxlen=MAX_MARKS)
        """(sequence number, mark {t: sim s, kind, text}, behind: its time before the epoch's latest
        frame when it came), oldest first."""
        self.frame_seq = 0
        """The sequence number taken at the latest frame sample (state, motors, wind)."""

    def mark(self, event: dict, seq) -> None:
        """An event of MARK_KINDS (the vehicle's own or a fleet's): a mark at its sim time; a
        collision already marked at that time is not marked twice."""
        t_s, kind = event["t_us"] / 1e6, event["kind"]
        if kind == "collision" and any(m["t"] == t_s and m["kind"] == kind for _, m, _ in self.marks):
            return
        behind = t_s < max(self.last_t_s.values())
        self.marks.append((next(seq), {"t": t_s, "kind": kind, "text": event["text"]}, behind))

    def take(self, topic: str, sample: dict, now: float, seq) -> None:
        if topic == "reference":
            if sample != self.reference:
                self.reference, self.reference_version = sample, self.reference_version + 1
            return
        if topic == samples.EVENTS_TOPIC:
            if sample["kind"] in MARK_KINDS:
                self.mark(sample, seq)
            return
        self.seen_s = now
        self.latest[topic] = sample
        t_s = sample["t_us"] / 1e6
        if t_s < self.last_t_s[topic] or t_s == self.last_t_s[topic] == 0:  # a reset: histories start afresh
            self.epoch += 1
            for history in self.history.values():
                history.clear()
            self.last_t_s = dict.fromkeys(HISTORY_TOPICS, -math.inf)
            self.anchor, self.rtf = None, None
            kept = [(q, m, b) for q, m, b in self.marks if (q > self.frame_seq or b) and m["t"] <= t_s]
            self.marks.clear()
            self.marks.extend(kept)
        self.frame_seq = next(seq)
        history = self.history[topic]
        if not history or t_s >= history[-1][1]["t"] + HISTORY_STEP_S - 1e-9:
            history.append((next(seq), _point(topic, sample, t_s)))
        self.last_t_s[topic] = t_s
        if topic == "state":
            if self.anchor is None:
                self.anchor = (now, t_s)
            elif now - self.anchor[0] >= RTF_WINDOW_S:
                self.rtf = (t_s - self.anchor[1]) / (now - self.anchor[0])
                self.anchor = (now, t_s)

    def points_after(self, last: int) -> dict[str, list[dict]]:
        """topic -> the history points numbered after `last`, oldest first."""
        return {topic: [p for _, p in itertools.takewhile(lambda sp: sp[0] > last, reversed(history))][::-1]
                for topic, history in self.history.items()}

    def marks_after(self, last: int) -> list[dict]:
        """The marks numbered after `last`, oldest first."""
        return [m for q, m, _ in self.marks if q > last]

    def last_point(self) -> int:
        """The sequence number of the latest history point or mark."""
        return max((q[-1][0] for q in (*self.history.values(), self.marks) if q), default=0)


class Fleet:
    """Every vehicle seen on the keys, and the count of malformed samples."""

    def __init__(self, clock=time.monotonic, trusted: frozenset[str] | None = None):
        """trusted: the only vehicle ids shown (None: any)."""
        self._clock = clock
        self._lock = threading.Lock()
        self._vehicles: dict[str, Vehicle] = {}
        self._seq = itertools.count(1)
        self.trusted = trusted
        self.malformed = 0
        self.malformed_last = ""
        self.refused = 0
        """Samples of vehicles not trusted, or beyond MAX_VEHICLES."""

    def receive(self, key: str, payload: bytes) -> None:
        """A sample as it arrived on `key`; a malformed one is counted and dropped."""
        try:
            vehicle_id, topic, sample = samples.parse(key, payload)
        except samples.Malformed as e:
            with self._lock:
                self.malformed += 1
                self.malformed_last = f"{key[:120]}: {e}"
            return
        if topic.startswith("fleet_"):   # the fleet's state: shown by its members' own samples
            if topic == "fleet_events" and sample["kind"] in MARK_KINDS:
                with self._lock:
                    for vid in sample["vehicle_ids"]:
                        if vid in self._vehicles:
                            self._vehicles[vid].mark(sample, self._seq)
            return
        now = self._clock()
        with self._lock:
            vehicle = self._vehicles.get(vehicle_id)
            if vehicle is None:
                if not self._room_for(vehicle_id, now):
                    self.refused += 1
                    return
                vehicle = self._vehicles[vehicle_id] = Vehicle(now)  # shown once it has a sample
            vehicle.take(topic, sample, now, self._seq)

    def _room_for(self, vehicle_id: str, now: float) -> bool:
        """Whether a new vehicle may be shown (trusted, and under MAX_VEHICLES, making room by
        forgetting the vehicle silent longest if it is stale). The lock is held."""
        if self.trusted is not None and vehicle_id not in self.trusted:
            return False
        if len(self._vehicles) < MAX_VEHICLES:
            return True
        oldest = min(self._vehicles, key=lambda vid: self._vehicles[vid].seen_s)
        if now - self._vehicles[oldest].seen_s <= STALE_S:
            return False
        del self._vehicles[oldest]
        return True

    def missing_references(self) -> list[str]:
        """The vehicles with samples but no reference yet."""
        with self._lock:
            return [vid for vid, v in self._vehicles.items() if v.reference is None and v.latest]

    def message(self, cursor: dict[str, list[int]]) -> dict:
        """What one page has not seen yet: every vehicle's latest samples, age and real-time factor,
        its history points and marks after the page's cursor (all of them after a reset: `reset`
        true), its reference when new; cursor (vehicle id -> [epoch, last point, reference version]) is
        advanced in place."""
        now = self._clock()
        out = {}
        with self._lock:
            for vid, v in self._vehicles.items():
                if not v.latest:
                    continue
                epoch, last, ref_version = cursor.get(vid, (-1, 0, 0))
                reset = epoch != v.epoch
                age_s = now - v.seen_s
                entry = {**v.latest, "age_s": age_s, "stale": age_s > STALE_S, "epoch": v.epoch, "reset": reset,
                         "rtf": 0.0 if age_s > RTF_WINDOW_S else v.rtf, "points": v.points_after(0 if reset else last),
                         "marks": v.marks_after(0 if reset else last)}
                if v.reference is not None and ref_version != v.reference_version:
                    entry["reference"] = v.reference
                cursor[vid] = [v.epoch, v.last_point(), v.reference_version]
                out[vid] = entry
            return {"vehicles": out, "stale_s": STALE_S, "malformed": self.malformed,
                    "malformed_last": self.malformed_last, "refused": self.refused}
