"""HIL_ACTUATOR_CONTROLS' controls <-> motor voltages, as the SITL applies them.

controls[0..n-1] travel as float32, n the airframe's rotor count (`rotor_count`: 4 for both
frames of vehicle.mixer); the SITL clamps each to [0, 1] and drives motor i with
V_i = Vmin + c_i (Vmax - Vmin), computed in float64 from the float32 value, with the active
SIM_VMIN and SIM_VMAX. controls[n..15] are ignored. The offline paths of the clients (feedforward,
Monte Carlo) apply the same round trip, so that they fly exactly the voltages the SITL flies.

`volts_from_controls` is the mapping; for one message it works on Python floats (the SITL's
per-frame path, no numpy call), for arrays of any shape elementwise in numpy, with the same
float64 operations, so both give the same bits.
"""
from __future__ import annotations

import functools

import numpy as np

from vehicle import Airframe
from vehicle.mixer import rotor_layout

MAX_CONTROLS = 16
"""HIL_ACTUATOR_CONTROLS.controls' length: at most 16 rotors."""


@functools.cache
def rotor_count(frame: str) -> int:
    """Controls read from each HIL_ACTUATOR_CONTROLS for an airframe of this frame: one per rotor,
    in the frame's numbering (cached: the SITL asks once a frame)."""
    return len(rotor_layout(frame, 1.0))


def padded(controls) -> list[float]:
    """The controls as HIL_ACTUATOR_CONTROLS.controls carries them: floats, 0 up to MAX_CONTROLS."""
    c = [float(v) for v in controls]
    return c + [0.0] * (MAX_CONTROLS - len(c))


def volts_from_controls(controls, airframe: Airframe):
    """Motor voltages [V] for normalised controls: Vmin + clamp(c, 0, 1) (Vmax - Vmin), float64.

    A sequence of floats (one message; only its first n are read, n the rotor count) gives a tuple
    of n floats; a numpy array or scalar (e.g. (K, n) controls of a whole flight, cast to float32
    first as the wire would) gives an array of the same shape."""
    vmin = airframe.vmin_v
    span = airframe.vmax_v - vmin
    if not isinstance(controls, (list, tuple)) and isinstance(controls, (np.ndarray, np.generic)):
        c = np.clip(np.asarray(controls, dtype=np.float32).astype(float), 0.0, 1.0)
        return vmin + c * span
    # clamp(c, 0, 1) inline (NaN -> 0, as min(1, max(0, c)) gives it): the SITL's per-frame path
    return tuple([vmin + (c if 0.0 < c < 1.0 else 1.0 if c >= 1.0 else 0.0) * span
                  for c in map(float, controls[:rotor_count(airframe.frame)])])


def controls_from_volts(volts_v, airframe: Airframe) -> np.ndarray:
    """Normalised controls c = (V - Vmin) / (Vmax - Vmin), clipped to [0, 1], as float32."""
    span = airframe.vmax_v - airframe.vmin_v
    c = (np.asarray(volts_v, dtype=float) - airframe.vmin_v) / span
    return np.clip(c, 0.0, 1.0).astype(np.float32)


def wire_volts(volts_v, airframe: Airframe) -> np.ndarray:
    """Voltages after the round trip through float32 controls: what the vehicle really gets, V."""
    return volts_from_controls(controls_from_volts(volts_v, airframe), airframe)
