"""The vehicle of the ArduPilot profile, whatever the parameters asked for."""
from __future__ import annotations

from vehicle import Params

from ..common.autopilot_vehicle import at_rest_on_ground

DEFAULT_RATE_HZ = 1200
"""ArduPilot's SIM_RATE_HZ default: one physics step per 833.3 us."""
MAX_H_S = 0.01
"""Longest RK4 substep: a frame of dt is integrated in ceil(dt / 0.01 s) substeps."""


def ardupilot_vehicle(params: Params, frame: str, rate_hz: float) -> Params:
    """The profile's vehicle: `frame` ('x' or 'plus'), ground contact, dt = 1 / rate_hz,
    h = min(dt, 0.01 s), at rest on the ground when INIT_Z <= 0; the rest as given."""
    dt_s = 1.0 / rate_hz
    return at_rest_on_ground(params.replace("airframe", frame=frame).replace("ground", enabled=True)
                             .replace("integration", dt_s=dt_s, h_s=min(dt_s, MAX_H_S)))
