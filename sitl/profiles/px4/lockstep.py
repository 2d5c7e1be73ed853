"""PX4's lock-step rule, as a pure state machine (no sockets, no physics).

Free-run: from a (re)start the SITL sends the sensors of every frame without waiting (PX4's boot
blocks until its first HIL_SENSOR) and steps with the motors off. The first HIL_ACTUATOR_CONTROLS
locks the step: from then on, after the sensors of t_k, the SITL waits for the controls whose
time_usec == t_k and steps with them; the wait is bounded by the link (`wait_s`), which then steps
with the last controls. Controls for another time are stale and ignored; non-finite ones rejected.
"""
from __future__ import annotations

import math
from enum import Enum

MOTORS = 4


class Verdict(Enum):
    STEP = "step"
    """The controls for t_k: step now."""
    STALE = "stale"
    """Finite controls for another time: ignored (the first ones still lock the step)."""
    REJECT = "reject"
    """A non-finite value in controls[0..3]: ignored."""


class Px4LockStep:
    def __init__(self):
        self.locked = False
        self.controls: tuple[float, ...] = (0.0,) * MOTORS
        """The controls the next step uses: the last accepted ones, all zero after a reset."""

    def reset(self) -> None:
        self.locked = False
        self.controls = (0.0,) * MOTORS

    def on_controls(self, time_usec: int, controls, t_k_us: int) -> Verdict:
        c = tuple(float(x) for x in controls[:MOTORS])
        if len(c) < MOTORS or not all(math.isfinite(x) for x in c):
            return Verdict.REJECT
        first = not self.locked
        self.locked = True
        if time_usec == t_k_us or first:
            self.controls = c
        return Verdict.STEP if time_usec == t_k_us else Verdict.STALE
