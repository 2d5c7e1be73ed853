"""The robustness cases: the controller's model off the vehicle's, a frame of extra delay, and the
state as float32 on the wire (docs/control.md section 6), each flown on the batch core over seeds
with the paper's wind."""
from __future__ import annotations

import numpy as np

from vehicle import Params

from . import flying, results
from .geometric import GeometricController
from .missions import Mission

MISMATCH = {"mass_kg": 0.10, "ixx_kgm2": -0.10, "iyy_kgm2": -0.10, "izz_kgm2": -0.10, "thrust_coeff_b": -0.05,
            "drag_coeff_d": 0.10, "motor_bm_radps2_per_v": 0.05, "motor_am2_per_rad": -0.05}
"""Relative errors of the controller's airframe: mass +10 %, inertia -10 %, b -5 %, d +10 %, Bm +5 %, Am2 -5 %."""
SEEDS = range(20)
"""The wind seeds of each case: the targets are worst-seed figures over 0..19."""


def mismatched(params: Params, sign: float) -> Params:
    """params with every MISMATCH error applied with `sign` (+1 as listed, -1 the opposite)."""
    a = params.airframe
    return params.replace("airframe", **{k: getattr(a, k) * (1.0 + sign * e) for k, e in MISMATCH.items()})


CASES = {
    "nominal": dict(sign=0.0, delay_frames=0, wire_state=False),
    "model +": dict(sign=1.0, delay_frames=0, wire_state=False),
    "model -": dict(sign=-1.0, delay_frames=0, wire_state=False),
    "one frame of extra delay": dict(sign=0.0, delay_frames=1, wire_state=False),
    "float32 state (the wire)": dict(sign=0.0, delay_frames=0, wire_state=True),
}
"""Each case: the sign of the model error, the extra delay in frames (the reference controller
predicts the rotor speeds through its own last voltages), whether the state is float32."""


def worst(mission: Mission, case: str, seeds=SEEDS, controller_cls=GeometricController,
          wire_state: bool | None = None) -> dict[str, float]:
    """The largest of each closed-loop metric (gcs_scripts.control.results) over `seeds`, mission
    flown by controller_cls in `case`; wire_state None takes the case's own."""
    o = CASES[case]
    believed = mismatched(mission.params, o["sign"]) if o["sign"] else mission.params
    flown = flying.fly_mission_offline(mission, controller_cls(believed), seeds=seeds, delay_frames=o["delay_frames"],
                               wire_state=o["wire_state"] if wire_state is None else wire_state)
    return {k: float(np.max(v)) for k, v in results.flight_metrics(mission, flown).items()}
