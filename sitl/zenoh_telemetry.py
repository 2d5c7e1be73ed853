"""Telemetry fan-out over Zenoh, seen from the SITL's loop: it feeds the publisher process.

A PublisherProcess is `python -m sitl.zenoh_publisher` (which owns the Zenoh session, builds and
puts the samples; keys there, the records in sitl.zenoh_records) and the pipe the loop writes it
records through: per frame a pickle of vehicle.Simulation.frame() and one write, a few
microseconds in the lock-step loop, with no lock shared with publishing. The pipe never blocks
the loop: it is non-blocking and enlarged to PIPE_BYTES where the system allows; a frame that finds
it full is dropped and counted (`dropped`), and the other records (events, parameters, ...) wait in
a backlog for the next chance, in order.

ZenohTelemetry is one vehicle with a publisher process of its own; ZenohFleetTelemetry is a whole
fleet with one publisher process: each member's telemetry (a VehicleTelemetry, the same records
under the member's slot, but its frames held until the world tick, which writes them all, one
pickle, and the fleet sample's record at once: one pickle and one write a tick, not one of each a
member), fleet events, and the fleet's
queries forwarded back through a second pipe (request lines) for the loop to answer. Neither
imports zenoh: the SITL's process never does.
"""
from __future__ import annotations

import fcntl
import itertools
import logging
import math
import os
import select
import subprocess
import sys
import threading

from wire.fleet import FLEET_QUERIES, FLEET_TOPICS, fleet_id, fleet_key
from wire.ros2_graph import default_namespace
from wire.zenoh import DEFAULT_PREFIX, TOPICS

from .geo import Home
from .zenoh_records import record, split_requests

PIPE_BYTES = 1 << 20
"""The pipe's capacity asked for (Linux): about 2,500 frames, half a second of a fast lock-step run."""
HOLD_FRAMES = 1000
"""Held frames (PublisherProcess.hold_frame) beyond which they are written without waiting for a flush."""
BACKLOG_BYTES = 4 << 20
"""Events and parameter records waiting for the pipe beyond which they are dropped too (counted)."""
START_TIMEOUT_S = 30.0
CLOSE_TIMEOUT_S = 10.0
_RESERVED = set("*$?#")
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


class PublisherProcess:
    """A running `python -m sitl.zenoh_publisher` and the non-blocking pipe to it; with
    `requests`, also the pipe back from it (a fleet's forwarded queries)."""

    def __init__(self, argv: list[str], priority: str = "idle", requests: bool = False):
        """argv: the publisher's options (session, --zenoh-prefix, --vehicle-id or --fleet, ...).
        Returns once the session is open; raises ValueError with a one-line message if it cannot
        be (bad endpoint or config file, port in use, ...)."""
        self.description = ""
        """How the publisher joined Zenoh (mode, endpoints, scouting), for the log."""
        self.dropped = 0
        """Droppable records (frames, fleet samples) not sent because the publisher was a full pipe behind."""
        self.dropped_other = 0
        """Other records dropped with BACKLOG_BYTES waiting (a publisher stalled)."""
        self.requests_fd: int | None = None
        """The read end of the pipe back (non-blocking), with `requests`."""
        self._priority = priority
        self._backlog = bytearray()
        self._held_frames: list[tuple[int, bool, tuple]] = []
        self._held = bytearray()
        self._held_records = 0
        self._lock = threading.Lock()
        """Taken by every write: a fleet's members may call from their links' threads."""
        self._never: int | None = None
        """The write end of a pipe nothing is written to, once the publisher's output ended."""
        self._proc = subprocess.Popen([sys.executable, "-m", "sitl.zenoh_publisher", *argv, "--priority", priority],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
        try:
            self._await_ready()
        except BaseException:
            self._proc.kill()
            self._proc.wait()
            raise
        if requests:
            self.requests_fd = self._proc.stdout.fileno()
            os.set_blocking(self.requests_fd, False)
        else:
            self._proc.stdout.close()
        self._fd = self._proc.stdin.fileno()
        os.set_blocking(self._fd, False)
        if hasattr(fcntl, "F_SETPIPE_SZ"):
            try:
                fcntl.fcntl(self._fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
            except OSError:
                pass  # above the system's limit: the default size works, with less slack

    @property
    def pid(self) -> int | None:
        """The publisher process's id while it runs under this object (None once closed)."""
        return self._proc.pid if self._proc is not None else None

    def _await_ready(self) -> None:
        out = self._proc.stdout   # unbuffered: readline takes the first line and not a byte more
        ready, _, _ = select.select([out], [], [], START_TIMEOUT_S)
        line = out.readline().decode(errors="replace").strip() if ready else ""
        status, _, text = line.partition(" ")
        if status == "ready":
            self.description = text
            return
        if status == "error":
            raise ValueError(text)
        code = self._proc.poll()
        raise ValueError(f"the Zenoh publisher (python -m sitl.zenoh_publisher) "
                         f"{'did not start in time' if code is None else f'exited with status {code}'}")

    def read_requests(self, into: bytearray) -> None:
        """Appends what the publisher has written back; at its end, `requests_fd` is made a pipe
        that never becomes readable (the loop that selects on it keeps the same number)."""
        while self._never is None:
            try:
                chunk = os.read(self.requests_fd, 1 << 16)
            except BlockingIOError:
                return
            if not chunk:
                log.warning("the Zenoh publisher stopped: no more fleet queries")
                never_read, self._never = os.pipe()
                os.dup2(never_read, self.requests_fd)
                os.close(never_read)
                return
            into += chunk

    def close(self) -> None:
        """Hands over what is left, ends the publisher's input and waits for it to publish it and
        close its session; a second call does nothing."""
        if self._proc is None:
            return
        with self._lock:
            self._flush()
            self._close()

    def _close(self) -> None:
        if self.dropped or self.dropped_other:
            log.warning("Zenoh: %d frames and %d other records not published (the publisher was a full "
                        "pipe behind)", self.dropped, self.dropped_other)
        try:
            os.set_blocking(self._fd, True)
            while self._backlog:
                self._write_backlog()
        except OSError:
            pass  # the publisher is gone: nothing to hand over
        self._proc.stdin.close()
        try:
            self._proc.wait(timeout=CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            log.warning("the Zenoh publisher did not finish in %g s: stopped", CLOSE_TIMEOUT_S)
            self._proc.kill()
            self._proc.wait()
        if self.requests_fd is not None:
            self._proc.stdout.close()
        if self._never is not None:
            os.close(self._never)
        self._proc = None

    def send(self, data: bytes, droppable: bool) -> None:
        """Writes one record without waiting, after the held ones: a droppable one (a frame, under
        PIPE_BUF bytes, so written whole or not at all) is dropped if the pipe is full or a backlog
        waits; any other goes to the backlog (up to BACKLOG_BYTES)."""
        with self._lock:
            self._flush()
            self._write(data, 1 if droppable else 0)

    def hold_frame(self, slot: int, latest_only: bool, frame: tuple) -> None:
        """Keeps a member's frame (vehicle.Simulation.frame(), immutable tuples) for the next flush
        (or send): a fleet's frames of one world tick then go as one pickle in one write, with
        what hold() kept. More than HOLD_FRAMES held are flushed at once."""
        with self._lock:
            self._held_frames.append((slot, latest_only, frame))
            if len(self._held_frames) >= HOLD_FRAMES:
                self._flush()

    def hold(self, data: bytes) -> None:
        """Keeps a droppable record (a fleet sample's) to go after the held frames at the next flush."""
        with self._lock:
            self._held += data
            self._held_records += 1

    def flush(self) -> None:
        """Writes the held records without waiting, in one write: dropped together if the pipe
        is full or a backlog waits, the rest of a partial write to the backlog."""
        with self._lock:
            self._flush()

    def _flush(self) -> None:
        frames, held, records = self._held_frames, self._held, self._held_records
        if frames:
            held = record("frames", frames) + held
            records += len(frames)
            self._held_frames = []
        if records:
            self._held, self._held_records = bytearray(), 0
            self._write(held, records)

    def _write(self, data: bytes, droppable: int) -> None:
        """data: records, `droppable` of which (0: none) may be dropped as a whole."""
        if self._proc is None or self._proc.stdin.closed:
            return
        try:
            if self._backlog:
                self._write_backlog()
            if not self._backlog:
                try:
                    written = os.write(self._fd, data)
                except BlockingIOError:
                    written = 0
                if written == len(data):
                    return
                if written == 0 and droppable:
                    self._drop(droppable)
                    return
                data = data[written:]
            elif droppable:
                self._drop(droppable)
                return
            if len(self._backlog) > BACKLOG_BYTES:
                self.dropped_other += 1
                return
            self._backlog += data
        except BrokenPipeError:
            self._lost()

    def _drop(self, records: int) -> None:
        if not self.dropped:
            why = (" (at idle priority it only gets CPU time nobody else wants; --zenoh-priority normal "
                   "publishes every frame, at the cost of step rate)" if self._priority == "idle" else "")
            log.warning("the Zenoh publisher is a full pipe behind: frames are being dropped%s", why)
        self.dropped += records

    def _write_backlog(self) -> None:
        try:
            del self._backlog[:os.write(self._fd, self._backlog)]
        except BlockingIOError:
            pass

    def _lost(self) -> None:
        code = self._proc.poll()
        log.warning("the Zenoh publisher stopped (status %s): no more telemetry", code)
        self._proc.stdin.close()
        self._backlog.clear()


class VehicleTelemetry:
    """A sitl.telemetry.Telemetry of one vehicle: its records to a publisher process under its slot."""

    def __init__(self, process: PublisherProcess, slot: int, base_key: str, every: int, on_close,
                 held: bool = False):
        """base_key: '<prefix>/<id>'; every: publish every every-th frame (k % every == 0);
        on_close: called by the first close(); held: frames are held for the process's next flush
        (a fleet's world tick) rather than written each."""
        self.keys = {topic: f"{base_key}/{topic}" for topic in TOPICS}
        self._process = process
        self._slot = slot
        self._every = every
        self._on_close = on_close
        self._sim = None
        """The simulation of the last frame: its time stamps events, a world tick may send it."""
        self._model = None
        """The parameters the publisher was last sent."""
        self._sent_k: int | None = None
        """The k of the last frame sent."""
        self._held = held

    def frame(self, sim) -> None:
        """State, motors and wind of t_k, when k is a multiple of `every`."""
        self._sim = sim
        if sim.k % self._every:
            return
        self._send_frame("frame", sim)

    def send_latest(self) -> None:
        """The last frame as the publisher's latest of this vehicle (not published on its own
        topics), unless it was sent: a fleet's world tick wants every member's current state."""
        sim = self._sim
        if sim is not None and sim.k != self._sent_k:
            self._send_frame("latest", sim)

    def event(self, kind: str, text: str) -> None:
        t_us = self._sim.t_us if self._sim is not None else 0
        self._process.send(record("event", (t_us, kind, text), self._slot), droppable=False)

    def params(self, values: dict[str, float]) -> None:
        self._process.send(record("params", values, self._slot), droppable=False)

    def close(self) -> None:
        """The vehicle's telemetry ends (on_close); later calls send nothing."""
        if self._on_close is not None:
            on_close, self._on_close = self._on_close, None
            self._process = _CLOSED
            on_close()

    def _send_frame(self, kind: str, sim) -> None:
        if sim.params is not self._model:
            self._model = sim.params
            self._process.send(record("model", sim.params, self._slot), droppable=False)
        self._sent_k = sim.k
        if self._held:
            frame = sim.frame()
            if type(frame[3]) is not tuple:   # the voltages as the caller gave them: held, they must not change
                frame = (*frame[:3], tuple(frame[3]), frame[4])
            self._process.hold_frame(self._slot, kind == "latest", frame)
        else:
            self._process.send(record(kind, sim.frame(), self._slot), droppable=True)


class _Closed:
    """Where a closed VehicleTelemetry sends: nowhere."""

    def send(self, data: bytes, droppable: bool) -> None:
        pass

    def hold_frame(self, slot: int, latest_only: bool, frame: tuple) -> None:
        pass


_CLOSED = _Closed()


class ZenohTelemetry(VehicleTelemetry):
    """A sitl.telemetry.Telemetry that runs a Zenoh publisher process of its own and feeds it."""

    def __init__(self, session_argv: list[str], prefix: str = DEFAULT_PREFIX, vehicle_id: str = "1",
                 every: int = 1, priority: str = "idle", ros2_argv: list[str] = ()):
        """session_argv: the publisher's options for joining Zenoh (--zenoh-listen ..., as
        sitl.zenoh_session reads them); priority: its CPU priority (sitl.zenoh_publisher.PRIORITIES);
        ros2_argv: its ROS 2 options (--ros2-namespace ..., sitl.telemetry.ros2_argv), none for no ROS 2.
        Returns once the session is open; raises ValueError with a one-line message if it cannot
        be (bad endpoint or config file, port in use, ...)."""
        base = key_prefix(prefix, vehicle_id, every)
        self.publisher = PublisherProcess(
            [*session_argv, "--zenoh-prefix", prefix, "--vehicle-id", vehicle_id, *ros2_argv], priority)
        super().__init__(self.publisher, 0, base, every, self.publisher.close)

    @property
    def description(self) -> str:
        return self.publisher.description

    @property
    def dropped(self) -> int:
        return self.publisher.dropped

    @property
    def dropped_other(self) -> int:
        return self.publisher.dropped_other

    @property
    def publisher_pid(self) -> int | None:
        return self.publisher.pid


class ZenohFleetTelemetry:
    """A sitl.telemetry.FleetTelemetry: one publisher process for the fleet of first instance
    `instance` and all its members (docs/zenoh.md section 9). Called from one thread (the loop's),
    members included."""

    def __init__(self, session_argv: list[str], prefix: str = DEFAULT_PREFIX, instance: int = 0, every: int = 1,
                 priority: str = "idle", answer_timeout_s: float | None = None, ros2_domain_id: int | None = None):
        """As ZenohTelemetry's; every: members' frames and the fleet sample every every-th
        (frame, world tick); answer_timeout_s: how long the publisher waits for an answer to a
        forwarded query (default sitl.zenoh_publisher.ANSWER_TIMEOUT_S); ros2_domain_id: every
        member's ROS 2 topics too, in that domain (None: none)."""
        self.fleet_id = fleet_id(instance)
        key_prefix(prefix, self.fleet_id, every)
        self.keys = {name: fleet_key(prefix, instance, name) for name in (*FLEET_TOPICS, *FLEET_QUERIES)}
        timeout = ["--answer-timeout-s", repr(answer_timeout_s)] if answer_timeout_s is not None else []
        ros2 = ["--ros2", "--ros2-domain-id", str(ros2_domain_id)] if ros2_domain_id is not None else []
        self.publisher = PublisherProcess(
            [*session_argv, "--zenoh-prefix", prefix, "--fleet", str(instance), *timeout, *ros2], priority,
            requests=True)
        self._prefix = prefix
        self._every = every
        self._ros2 = ros2_domain_id is not None
        self._members: dict[str, VehicleTelemetry] = {}
        self._namespaces: dict[str, str] = {}
        """With ROS 2: each member's namespace -> its vehicle id."""
        self._slots = itertools.count()
        self._ticks = 0
        self._t_us = 0
        self._requests = bytearray()

    @property
    def description(self) -> str:
        return self.publisher.description

    def member(self, vehicle_id: str, offset_ned_m: tuple[float, float, float], home=None) -> VehicleTelemetry:
        """The telemetry of a new member, keys `<prefix>/<vehicle_id>/*` as the vehicle alone;
        offset_ned_m: its home in the world frame (m, NED from the world origin); home: its
        sitl.geo.Home (None: the default home), the origin of its ROS 2 GNSS fix. Its close()
        removes its keys. Raises ValueError (one line) for an id that is no key chunk, is the
        fleet's own or a member's already (or, with ROS 2, gives another member's namespace), or an
        offset that is not 3 finite numbers."""
        base = key_prefix(self._prefix, vehicle_id, self._every)
        if vehicle_id == self.fleet_id:
            raise ValueError(f"vehicle id {vehicle_id!r}: the fleet's own keys have it")
        if vehicle_id in self._members:
            raise ValueError(f"vehicle id {vehicle_id!r}: a member has it already")
        namespace = default_namespace(self._prefix, f"vehicle{vehicle_id}") if self._ros2 else None
        if namespace in self._namespaces:
            raise ValueError(f"vehicle id {vehicle_id!r}: its ROS 2 namespace {namespace} is member "
                             f"{self._namespaces[namespace]}'s already")
        offset = tuple(float(v) for v in offset_ned_m)
        if len(offset) != 3 or not all(map(math.isfinite, offset)):
            raise ValueError(f"offset {offset_ned_m!r}: expected 3 finite numbers (north, east, down, m)")
        slot = next(self._slots)
        home = Home() if home is None else home
        self.publisher.send(record("join", (vehicle_id, offset, (home.lat_deg, home.lon_deg, home.alt_m)), slot),
                            droppable=False)
        member = VehicleTelemetry(self.publisher, slot, base, self._every,
                                  lambda: self._leave(vehicle_id, slot, namespace), held=True)
        self._members[vehicle_id] = member
        if namespace is not None:
            self._namespaces[namespace] = vehicle_id
        return member

    def world(self, t_us: int, members: list[tuple[str, int, bool]]) -> None:
        """A world tick at t_us: every every-th call the fleet sample of `members` ((vehicle id,
        missed ticks so far, frozen), in order), each member's state its latest frame. The
        members' frames since the last tick go with it, in one write."""
        self._t_us = t_us
        tick, self._ticks = self._ticks, self._ticks + 1
        if tick % self._every == 0:
            for vehicle_id, _, _ in members:
                member = self._members.get(vehicle_id)
                if member is not None:
                    member.send_latest()
            self.publisher.hold(record("world", (t_us, members)))
        self.publisher.flush()

    def event(self, kind: str, text: str, vehicle_ids: list[str]) -> None:
        """A fleet event ('collision', 'spawn', 'despawn', 'frozen', 'removed', 'missed') about
        `vehicle_ids`, stamped with the last world tick's time."""
        self.publisher.send(record("fleet_event", (self._t_us, kind, text, list(vehicle_ids))), droppable=False)

    def fileno(self) -> int:
        """Readable when forwarded queries wait (or the publisher ended: then requests() makes it
        a descriptor that never becomes readable again, keeping its number)."""
        return self.publisher.requests_fd

    def requests(self) -> list[tuple[int, str, dict]]:
        """The queries waiting: (request id, 'spawn'|'despawn'|'members', the payload, {} if none)."""
        self.publisher.read_requests(self._requests)
        return split_requests(self._requests)

    def answer(self, request_id: int, reply: dict) -> None:
        """The reply to a request (a JSON object; one with an "error" key is sent as Zenoh's error
        reply); one past the publisher's timeout is dropped there."""
        self.publisher.send(record("answer", (request_id, reply)), droppable=False)

    def close(self) -> None:
        """Ends the publisher (its members' keys and the fleet's go); a second call does nothing."""
        self.publisher.close()

    def _leave(self, vehicle_id: str, slot: int, namespace: str | None) -> None:
        del self._members[vehicle_id]
        self._namespaces.pop(namespace, None)
        self.publisher.send(record("leave", None, slot), droppable=False)
