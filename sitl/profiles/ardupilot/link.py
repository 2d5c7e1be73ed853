"""The JSON backend link: ArduPilot's servo packets in over UDP, one answer out per packet.

Each servo packet is judged by the lock-step rule (lockstep.py): a new frame_count steps the
vehicle once with the packet's motor outputs (motors.py) and is answered with the new state
(answer.py) once the frame is done (`core.submit`: at once alone; a fleet member when its world
has integrated it, the link then served in the fleet's own loop: `read`, `duties_if_due`); a
repeat is answered again without a step, unless it crossed the answer: one that comes while its
frame is not yet done, or within CROSSING_S after its answer went (ArduPilot re-sends only after
a second without an answer: such a repeat was on its way before the answer came, and a second
answer would be read as the next frame's); a (re)start resets the vehicle to its initial state
at t = 0 with dt = 1 / frame_rate, then steps. Datagrams that are no servo packet, an
out-of-range frame_rate, stale frame counts and packets of a second source while the first is
alive (lockstep.py) are counted in core.drops and never answered; time never moves on them. The
SITL's ground-station link (`gcs`, optional) is served in between.
"""
from __future__ import annotations

import functools
import logging
import math
import socket
import time
from collections import Counter

from sitl import datagrams
from sitl.core import VehicleCore

from . import answer, packets
from .lockstep import FrameRule, Verdict
from .motors import PWM_INDEX, controls_from_pwm
from .profile import ardupilot_vehicle

log = logging.getLogger("sitl.ardupilot")

MIN_RATE_HZ = 50
MAX_RATE_HZ = 10000
"""frame_rate accepted, Hz (ArduPilot takes steps of (0, 0.1) s; below 50 Hz nothing flies)."""
GCS_PERIOD_S = 0.005
CROSSING_S = 0.2
"""A repeat within this long after its frame's answer crossed it, s (ArduPilot re-sends after 1 s)."""
"""The ground-station link is looked at this often at least while ArduPilot steps."""
LOG_PERIOD_S = 5.0


class ArduPilotLink:
    def __init__(self, core: VehicleCore, sock: socket.socket, frame: str, gcs=None,
                 spin_s: float = 300e-6, clock=time.monotonic):
        self.core = core
        self.sock = sock
        sock.setblocking(False)
        self.frame = frame
        self._index = PWM_INDEX[frame]
        self.gcs = gcs
        self.spin_s = spin_s
        self.clock = clock
        self.rule = FrameRule()
        self.rate_hz: int | None = None
        self.stats: Counter[str] = Counter()
        self._answer = b""
        self._to = None
        """The address whose frame is submitted and not yet done (its answer goes when it is)."""
        self._answered_s = -math.inf
        """Wall time at which the last frame's answer went."""
        self._next_log_s: dict[str, float] = {}
        self._gcs_due_s = 0.0
        self._spin_until_s = -math.inf

    def serve_forever(self) -> None:
        while True:
            self.turn()

    def turn(self) -> None:
        """Wait for a datagram (polling for spin_s after the last one), handle it, then the
        ground-station link when it has input or its period is up."""
        now = self.clock()
        rlist = [self.sock] if self.gcs is None else [self.sock, self.gcs.sock]
        timeout = 0.0 if now < self._spin_until_s else None if self.gcs is None else max(0.0, self._gcs_due_s - now)
        readable, _ = datagrams.wait(rlist, timeout)
        if self.sock in readable:
            self.read()
            self._spin_until_s = self.clock() + self.spin_s
        if self.gcs is not None:
            now = self.clock()
            if now >= self._gcs_due_s or self.gcs.sock in readable:
                self.gcs.turn(0)
                self._gcs_due_s = now + GCS_PERIOD_S

    def read(self) -> None:
        """Handle the next datagram waiting on the socket, if any (one per readiness: the loops
        wait again before the next, and ArduPilot sends one packet per frame)."""
        got = datagrams.receive(self.sock, self.core.drops)
        if got is not None:
            self.on_datagram(*got)

    def readers(self) -> list:
        """(socket, its handler) of each socket, for a loop that serves the link (sitl.fleet)."""
        return [(self.sock, self.read)] + ([] if self.gcs is None else [(self.gcs.sock, self.gcs.read)])

    @property
    def duty_due_s(self) -> float:
        """Wall time from which the ground-station link has a duty due (inf without one)."""
        return math.inf if self.gcs is None else self.gcs.duty_due_s

    def duties_if_due(self, now_s: float) -> None:
        """The ground-station link's wall-clock duties, if one is due (a loop that serves the link)."""
        if self.gcs is not None:
            self.gcs.duties_if_due(now_s)

    def on_datagram(self, data: bytes, addr) -> None:
        try:
            self._on_datagram(data, addr)
        except Exception:  # a bug on one packet must not take the vehicle down
            log.exception("internal error on a packet from %s", addr)
            self.core.drops["internal_error"] += 1

    def _on_datagram(self, data: bytes, addr) -> None:
        try:
            pkt = packets.parse(data)
        except packets.BadPacket as e:
            self.core.drops[f"ardupilot_{e.reason}"] += 1
            return
        if not MIN_RATE_HZ <= pkt.frame_rate_hz <= MAX_RATE_HZ:
            self.core.drops["ardupilot_bad_frame_rate"] += 1
            self._log_every("rate", "frame_rate %d Hz from %s refused (must lie in [%d, %d])",
                            pkt.frame_rate_hz, addr, MIN_RATE_HZ, MAX_RATE_HZ)
            return
        now_s = self.clock()
        decision = self.rule.judge(addr, pkt.frame_count, now_s)
        verdict = decision.verdict
        if verdict is Verdict.REPEAT:
            self.stats["repeats"] += 1
            if self._to is None and now_s - self._answered_s >= CROSSING_S:
                self._send(addr)
            else:
                self.stats["crossed_repeats"] += 1
            return
        if verdict is Verdict.STALE:
            self.core.drops["ardupilot_stale_frame"] += 1
            return
        if verdict is Verdict.REFUSED:
            self.core.drops["ardupilot_other_source"] += 1
            self._log_every("source", "servo packet from %s refused: ArduPilot at %s is alive (a new source is "
                            "taken after %.0f s of its silence)", addr, self.rule.source, self.rule.silence_s)
            return
        if verdict is Verdict.START or verdict is Verdict.RESTART:
            self._start(pkt.frame_rate_hz, decision.reason or f"first packet from {addr}")
        elif verdict is Verdict.JUMP:
            self.stats["jumps"] += 1
            self._log_every("jump", "frame_count jumped from %d to %d (%d skipped); stepped once",
                            pkt.frame_count - decision.skipped - 1, pkt.frame_count, decision.skipped)
        if pkt.frame_rate_hz != self.rate_hz:
            self.stats["rate_mismatches"] += 1
            self._log_every("mismatch", "frame_rate %d Hz, stepping at %d Hz until ArduPilot restarts",
                            pkt.frame_rate_hz, self.rate_hz)
        core = self.core
        self.stats["steps"] += 1
        self._to = addr
        core.submit(core.volts_from_controls(controls_from_pwm(pkt.pwm_us, self._index)), self._answered)

    def close(self) -> None:
        """Its sockets closed (the JSON backend's and the ground stations')."""
        self.sock.close()
        if self.gcs is not None:
            self.gcs.sock.close()

    def _answered(self) -> None:
        """The frame is done: its state goes to the address that asked for it."""
        addr, self._to = self._to, None
        self._answer = answer.encode(answer.state_values(self.core.sim))
        self._answered_s = self.clock()   # before it goes: a repeat sent CROSSING_S after it came is answered
        self._send(addr)

    def _start(self, rate_hz: int, why: str) -> None:
        """The profile's vehicle at dt = 1 / rate_hz, reset to its initial state at t = 0."""
        core = self.core
        core.require(functools.partial(ardupilot_vehicle, frame=self.frame, rate_hz=rate_hz))
        core.reset()   # a frame that was waiting is dropped with its answer
        self._to = None
        self.rate_hz = rate_hz
        self.stats["restarts" if self.stats["starts"] else "starts"] += 1
        log.info("ArduPilot (re)start (%s): vehicle reset, stepping at %d Hz", why, rate_hz)

    def _send(self, addr) -> None:
        try:
            self.sock.sendto(self._answer, addr)
        except OSError:
            self.core.drops["send_error"] += 1

    def _log_every(self, key: str, fmt: str, *args) -> None:
        """A warning, at most one per LOG_PERIOD_S for each key."""
        now = self.clock()
        if now >= self._next_log_s.get(key, 0.0):
            self._next_log_s[key] = now + LOG_PERIOD_S
            log.warning(fmt, *args)
