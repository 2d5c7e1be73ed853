"""The lock-step rule of the UDP driver link, as a pure state machine (no sockets, no physics).

The SITL holds t_k. A HIL_ACTUATOR_CONTROLS from `peer` with time_usec:
- == t_k, finite controls, from the driver (or from anyone while there is none; that peer becomes
  the driver until the next reset): STEP (integrate one frame, answer with the bundle of t_(k+1));
- == t_(k-1) from the driver (our answer was lost): RESEND the bundle of t_k, no step;
- anything else, a non-finite control (of those the vehicle reads: one per rotor), or another peer while a driver exists: REJECT with
  a reason; the caller sends a STATUSTEXT and the bundle of t_k. Time never moves on a rejection.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum


class Verdict(Enum):
    STEP = "step"
    RESEND = "resend"
    REJECT = "reject"


@dataclass(frozen=True)
class Decision:
    verdict: Verdict
    reason: str = ""
    """For REJECT: a short line for the STATUSTEXT (at most 50 characters)."""


STEP = Decision(Verdict.STEP)
RESEND = Decision(Verdict.RESEND)
"""The two verdicts without a reason, made once (a frozen dataclass costs a microsecond a frame)."""


class LockStep:
    def __init__(self):
        self.driver = None
        """The peer that owns the vehicle since the last reset, or None."""

    def reset(self) -> None:
        """A reset frees the vehicle: the next peer to step becomes the driver."""
        self.driver = None

    def judge(self, peer, time_usec: int, controls, t_k_us: int, t_prev_us: int | None) -> Decision:
        """The verdict on one HIL_ACTUATOR_CONTROLS whose `controls` are those the vehicle reads
        (one per rotor); t_prev_us is t_(k-1), None at k = 0. A STEP makes `peer` the driver if
        there was none."""
        for c in controls:
            if not math.isfinite(c):
                return Decision(Verdict.REJECT, f"rejected: non-finite control, t={t_k_us}")
        if self.driver is not None and peer != self.driver:
            return Decision(Verdict.REJECT, "rejected: another peer drives")
        if time_usec == t_k_us:
            self.driver = peer
            return STEP
        if t_prev_us is not None and time_usec == t_prev_us and self.driver is not None:
            return RESEND
        return Decision(Verdict.REJECT, f"rejected: expected time_usec={t_k_us}")
