"""Telemetry fan-out over Zenoh, seen from the SITL's loop: it feeds the publisher process.

ZenohTelemetry starts `python -m sitl.zenoh_publisher` (which owns the Zenoh session, builds and
puts the samples; keys and record protocol there) and writes it records through a pipe: per
frame a pickle of vehicle.Simulation.frame() and one write, about 7 us in the lock-step loop,
with no lock shared with publishing. The pipe never blocks the loop: it is non-blocking and enlarged to PIPE_BYTES where the system
allows; a frame that finds it full is dropped and counted (`dropped`), and the other records
(events, parameters) wait in a backlog for the next chance, in order.
"""
from __future__ import annotations

import fcntl
import logging
import os
import select
import subprocess
import sys

from wire.zenoh import DEFAULT_PREFIX, TOPICS

from .zenoh_publisher import record

PIPE_BYTES = 1 << 20
"""The pipe's capacity asked for (Linux): about 2,500 frames, half a second of a fast lock-step run."""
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


class ZenohTelemetry:
    """A sitl.telemetry.Telemetry that runs a Zenoh publisher process and feeds it."""

    def __init__(self, session_argv: list[str], prefix: str = DEFAULT_PREFIX, vehicle_id: str = "1",
                 every: int = 1, priority: str = "idle", ros2_argv: list[str] = ()):
        """session_argv: the publisher's options for joining Zenoh (--zenoh-listen ..., as
        sitl.zenoh_session reads them); priority: its CPU priority (sitl.zenoh_publisher.PRIORITIES);
        ros2_argv: its ROS 2 options (--ros2-namespace ..., sitl.telemetry.ros2_argv), none for no ROS 2.
        Returns once the session is open; raises ValueError with a one-line message if it cannot
        be (bad endpoint or config file, port in use, ...)."""
        base = key_prefix(prefix, vehicle_id, every)
        self.keys = {topic: f"{base}/{topic}" for topic in TOPICS}
        self.description = ""
        """How the publisher joined Zenoh (mode, endpoints, scouting), for the log."""
        self.dropped = 0
        """Frames not published because the publisher was a full pipe behind."""
        self.dropped_other = 0
        """Events and parameter records dropped with BACKLOG_BYTES waiting (a publisher stalled)."""
        self._every = every
        self._priority = priority
        self._sim = None
        """The simulation of the last frame: its time stamps events."""
        self._model = None
        """The parameters the publisher was last sent."""
        self._backlog = bytearray()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "sitl.zenoh_publisher", *session_argv,
             "--zenoh-prefix", prefix, "--vehicle-id", vehicle_id, "--priority", priority, *ros2_argv],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
        try:
            self._await_ready()
        except BaseException:
            self._proc.kill()
            self._proc.wait()
            raise
        self._fd = self._proc.stdin.fileno()
        os.set_blocking(self._fd, False)
        if hasattr(fcntl, "F_SETPIPE_SZ"):
            try:
                fcntl.fcntl(self._fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
            except OSError:
                pass  # above the system's limit: the default size works, with less slack

    @property
    def publisher_pid(self) -> int | None:
        """The publisher process's id while it runs under this object (None once closed)."""
        return self._proc.pid if self._proc is not None else None

    def _await_ready(self) -> None:
        out = self._proc.stdout
        ready, _, _ = select.select([out], [], [], START_TIMEOUT_S)
        line = out.readline().decode(errors="replace").strip() if ready else ""
        out.close()
        status, _, text = line.partition(" ")
        if status == "ready":
            self.description = text
            return
        if status == "error":
            raise ValueError(text)
        code = self._proc.poll()
        raise ValueError(f"the Zenoh publisher (python -m sitl.zenoh_publisher) "
                         f"{'did not start in time' if code is None else f'exited with status {code}'}")

    # --- the Telemetry calls, on the SITL loop's thread ------------------------------------------

    def frame(self, sim) -> None:
        """State, motors and wind of t_k, when k is a multiple of `every`."""
        self._sim = sim
        if sim.k % self._every:
            return
        if sim.params is not self._model:
            self._model = sim.params
            self._send(record("model", sim.params), droppable=False)
        self._send(record("frame", sim.frame()), droppable=True)

    def event(self, kind: str, text: str) -> None:
        t_us = self._sim.t_us if self._sim is not None else 0
        self._send(record("event", (t_us, kind, text)), droppable=False)

    def params(self, values: dict[str, float]) -> None:
        self._send(record("params", values), droppable=False)

    def close(self) -> None:
        """Hands over what is left, ends the publisher's input and waits for it to publish it and
        close its session; a second call does nothing."""
        if self._proc is None:
            return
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
        self._proc = None

    # --- the pipe ---------------------------------------------------------------------------------

    def _send(self, data: bytes, droppable: bool) -> None:
        """Writes one record without waiting: a droppable one (a frame, under PIPE_BUF bytes, so
        written whole or not at all) is dropped if the pipe is full or a backlog waits; any other
        goes to the backlog (up to BACKLOG_BYTES)."""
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
                    self._drop_frame()
                    return
                data = data[written:]
            elif droppable:
                self._drop_frame()
                return
            if len(self._backlog) > BACKLOG_BYTES:
                self.dropped_other += 1
                return
            self._backlog += data
        except BrokenPipeError:
            self._lost()

    def _drop_frame(self) -> None:
        if not self.dropped:
            why = (" (at idle priority it only gets CPU time nobody else wants; --zenoh-priority normal "
                   "publishes every frame, at the cost of step rate)" if self._priority == "idle" else "")
            log.warning("the Zenoh publisher is a full pipe behind: frames are being dropped%s", why)
        self.dropped += 1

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

