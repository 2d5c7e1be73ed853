"""What a value becomes on the MAVLink wire, shared by every path that must agree bit for bit.

HIL_ACTUATOR_CONTROLS carries normalised controls as float32; the SITL clamps each to [0, 1] and
drives the motor with V = Vmin + c (Vmax - Vmin), computed in float64 from the float32 value.
PARAM_SET carries float32 too: the SITL reads the value as the shortest decimal that rounds to
the same float32 (0.468f sets 0.468), so an INIT_* value reaches it rounded that way. The
offline paths (feedforward, Monte Carlo) apply the same round trips, so that they fly exactly the
numbers the SITL flies.
"""
from __future__ import annotations

import numpy as np

from vehicle import Airframe, param_names


def controls_from_volts(volts_v, airframe: Airframe) -> np.ndarray:
    """Normalised controls c = (V - Vmin) / (Vmax - Vmin), clipped to [0, 1], as float32."""
    span = airframe.vmax_v - airframe.vmin_v
    c = (np.asarray(volts_v, dtype=float) - airframe.vmin_v) / span
    return np.clip(c, 0.0, 1.0).astype(np.float32)


def volts_from_controls(controls, airframe: Airframe) -> np.ndarray:
    """The voltages the SITL applies for float32 controls: Vmin + c (Vmax - Vmin), float64, V."""
    c = np.clip(np.asarray(controls, dtype=np.float32).astype(float), 0.0, 1.0)
    return airframe.vmin_v + c * (airframe.vmax_v - airframe.vmin_v)


def wire_volts(volts_v, airframe: Airframe) -> np.ndarray:
    """Voltages after the round trip through float32 controls: what the vehicle really gets, V."""
    return volts_from_controls(controls_from_volts(volts_v, airframe), airframe)


def wire_float(values) -> tuple[float, ...]:
    """Each value as a PARAM_SET delivers it: the shortest decimal of its float32, read as float64."""
    return tuple(param_names.from_float32(float(v)) for v in np.asarray(values, dtype=float))


SCENARIO_SET = ("WIND_ENABLE", "WIND_SEED", "SIM_GROUND")
"""Besides INIT_*, the parameters a scenario sets; the others it only checks (see flight.fly_mavlink)."""
