"""The vehicle of the PX4 profile, whatever the parameters asked for."""
from __future__ import annotations

from vehicle import Params

from ..common.autopilot_vehicle import at_rest_on_ground

DT_S = 0.004
"""PX4 integrates its IMU at 250 Hz in SITL: one HIL_SENSOR every 4,000 us."""


def px4_vehicle(params: Params) -> Params:
    """The PX4 profile's vehicle: X frame, ground contact, dt = h = 4 ms; the rest as given. A
    vehicle that starts on the ground (INIT_Z <= 0) starts at rest on it: sunk by m g / k into the
    ground spring, so that PX4 sees no settling bounce at boot."""
    return at_rest_on_ground(params.replace("airframe", frame="x").replace("ground", enabled=True)
                             .replace("integration", dt_s=DT_S, h_s=DT_S))
