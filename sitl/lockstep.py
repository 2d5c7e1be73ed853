"""The lock-step rule of the UDP driver link, as a pure state machine (no sockets, no physics).

The SITL holds t_k. A HIL_ACTUATOR_CONTROLS from `peer` with time_usec:
- == t_k, finite controls, from the driver (or from anyone while there is none, or while the
  driver's role has lapsed): STEP (integrate one frame, answer with the bundle of t_(k+1)); that
  peer is the driver from then on;
- == t_(k-1) from the driver (our answer was lost): RESEND the bundle of t_k, no step;
- anything else, or a non-finite control (of those the vehicle reads: one per rotor): REJECT with
  a reason; from another peer while the driver is alive: REJECT naming the driver (`by`). The
  caller sends a STATUSTEXT and the bundle of t_k. Time never moves on a rejection.

The driver: the peer that stepped last, or reset last (the lock-step link claim()s the vehicle
for a reset's sender, so that the flight it starts is its own). Its role lapses when it has neither stepped, been re-sent a
bundle nor reset for `lapse_s` seconds of wall-clock time (a crashed script does not hold the
vehicle forever), or at once when it releases it (MAV_CMD_RELEASE). A lapsed driver stays the
driver until another peer steps or resets: alone, a driver that pauses loses nothing.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from enum import Enum

DRIVER_LAPSE_S = 5.0
"""Seconds of wall-clock time without a step or reset after which the driver's role lapses (the
udp profile's --driver-lapse-s)."""


class Verdict(Enum):
    STEP = "step"
    RESEND = "resend"
    REJECT = "reject"


@dataclass(frozen=True)
class Decision:
    verdict: Verdict
    reason: str = ""
    """For REJECT: a short line for the STATUSTEXT (at most 50 characters); empty when `by` is set."""
    by: object = None
    """For REJECT: the live driver that keeps this peer from stepping, else None."""


STEP = Decision(Verdict.STEP)
RESEND = Decision(Verdict.RESEND)
"""The two verdicts without a reason, made once (a frozen dataclass costs a microsecond a frame)."""


class LockStep:
    def __init__(self, lapse_s: float = DRIVER_LAPSE_S, clock=time.monotonic):
        """lapse_s: see DRIVER_LAPSE_S; clock: seconds of wall-clock time (monotonic)."""
        self.driver = None
        """The peer that drives the vehicle, or None (after a release, and at the start)."""
        self.lapse_s = lapse_s
        self.clock = clock
        self._driven_s = -math.inf
        """When the driver last stepped, was re-sent a bundle or reset (clock seconds)."""

    def reset(self) -> None:
        """A reset frees the vehicle: the next peer to step becomes the driver (claim() makes the
        peer that asked for the reset the driver)."""
        self.driver = None

    def claim(self, peer) -> None:
        """`peer` drives from now on (it reset the vehicle; holder(peer) was None)."""
        self.driver, self._driven_s = peer, self.clock()

    def release(self, peer) -> bool:
        """`peer` stops driving; False if it was not the driver (nothing changes)."""
        if peer != self.driver or peer is None:
            return False
        self.driver = None
        return True

    def holder(self, peer, now_s: float | None = None):
        """The live driver that keeps `peer` from stepping or resetting, or None (there is no
        driver, `peer` is the driver, or the driver's role has lapsed); now_s: the clock's time
        (read here if None)."""
        if self.driver is None or peer == self.driver:
            return None
        if (self.clock() if now_s is None else now_s) - self._driven_s >= self.lapse_s:
            return None
        return self.driver

    def judge(self, peer, time_usec: int, controls, t_k_us: int, t_prev_us: int | None) -> Decision:
        """The verdict on one HIL_ACTUATOR_CONTROLS whose `controls` are those the vehicle reads
        (one per rotor); t_prev_us is t_(k-1), None at k = 0. A STEP makes `peer` the driver."""
        for c in controls:
            if not math.isfinite(c):
                return Decision(Verdict.REJECT, f"rejected: non-finite control, t={t_k_us}")
        now_s = self.clock()
        driver = self.holder(peer, now_s)
        if driver is not None:
            return Decision(Verdict.REJECT, by=driver)
        if time_usec == t_k_us:
            self.driver, self._driven_s = peer, now_s
            return STEP
        if t_prev_us is not None and time_usec == t_prev_us and self.driver == peer:
            self._driven_s = now_s
            return RESEND
        return Decision(Verdict.REJECT, f"rejected: expected time_usec={t_k_us}")
