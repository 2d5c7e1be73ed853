"""Closed-loop missions: a reference to track, the truth the vehicle flies, and how long.

- line, circle: the paper's references (gcs_scripts.openloop.scenarios), started on the reference as the
  open-loop flights are (initial state, rotor speeds, ground off);
- takeoff: from rest on the ground with the rotors stopped, ground contact on: climb to 1 m in
  3 s, hold 5 s, land in 3 s, then the motors are off (the controller is no longer asked) for 1 s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle import Params

from ..openloop import scenarios
from ..openloop.flatness import flat_state
from ..references import ORDERS, Takeoff
from .interface import FlatOutput

MISSIONS = ("line", "circle", "takeoff")
TAKEOFF = Takeoff()
MOTORS_OFF_S = TAKEOFF.land_start_s + TAKEOFF.land_s
HOLD_WINDOW_S = (TAKEOFF.climb_s, TAKEOFF.land_start_s)


@dataclass(frozen=True)
class Mission:
    name: str
    params: Params                  # the truth the vehicle flies: initial state, wind, ground
    reference: object               # .derivatives(t) -> (5, K, 3), gcs_scripts.references
    n_frames: int
    motors_off_frame: int | None    # from this frame on the motors get Vmin, the controller is not asked

    @property
    def t_s(self) -> np.ndarray:
        return np.arange(self.n_frames + 1) * self.params.integration.dt_s

    @property
    def reference_enu_m(self) -> np.ndarray:
        """(K + 1, 3) p_ref(t_k), m, ENU."""
        return self.reference.derivatives(self.t_s)[0]

    def flat_outputs(self) -> list[FlatOutput]:
        """The reference at t_0 .. t_(K-1), one FlatOutput per frame (yaw 0)."""
        d = self.reference.derivatives(self.t_s[:-1]).transpose(1, 0, 2).tolist()
        return [FlatOutput(*map(tuple, frame[:ORDERS])) for frame in d]

    def shortened(self, n_frames: int) -> "Mission":
        if n_frames < 1:
            raise ValueError(f"a mission needs at least one frame, not {n_frames}")
        return Mission(self.name, self.params, self.reference, min(n_frames, self.n_frames), self.motors_off_frame)

    def check_limits(self, believed: Params) -> None:
        """LimitError if the reference needs more than docs/model.md section 6 allows (as open loop)."""
        flat_state(self.reference, believed, self.t_s[:self._flown_frames()])

    def _flown_frames(self) -> int:
        return self.n_frames if self.motors_off_frame is None else min(self.n_frames, self.motors_off_frame)


def build(name: str, wind: bool = False, seed: int = 0, params: Params | None = None) -> Mission:
    """The mission `name` (one of MISSIONS) on the truth `params` (the paper's by default)."""
    if name in scenarios.REFERENCES:
        plan = scenarios.build(name, params, wind=wind, seed=seed)
        return Mission(name, plan.params, scenarios.REFERENCES[name], plan.n_frames, None)
    if name == "takeoff":
        p = (params or Params()).replace("wind", enabled=wind, seed=seed)
        dt = p.integration.dt_s
        return Mission(name, p, TAKEOFF, round(TAKEOFF.duration_s / dt), round(MOTORS_OFF_S / dt))
    raise ValueError(f"unknown mission {name!r} (known: {', '.join(MISSIONS)})")
