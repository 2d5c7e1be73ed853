"""The robustness cases: the controller's model off the vehicle's, a frame of extra delay, and the
state as float32 on the wire (docs/control.md section 6)."""
from __future__ import annotations

from vehicle import Params

MISMATCH = {"mass_kg": 0.10, "ixx_kgm2": -0.10, "iyy_kgm2": -0.10, "izz_kgm2": -0.10, "thrust_coeff_b": -0.05,
            "drag_coeff_d": 0.10, "motor_bm_radps2_per_v": 0.05, "motor_am2_per_rad": -0.05}
"""Relative errors of the controller's airframe: mass +10 %, inertia -10 %, b -5 %, d +10 %, Bm +5 %, Am2 -5 %."""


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
"""Each case: the sign of the model error, the extra delay in frames, whether the state is float32."""
