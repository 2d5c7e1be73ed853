"""The physics' answer to a servo packet: one JSON object as ArduPilot's parser reads it, framed
"\\n{...}\\n", no spaces (its parser expects a value right after each ':' and ',').

timestamp: sim time, s; imu.gyro: body rates, rad/s, FRD; imu.accel_body: the specific force,
m/s^2, FRD ((0, 0, -g) at rest, level); position: m, NED from home; velocity: m/s, NED;
quaternion: (w, x, y, z), NED <- FRD. Frames through vehicle.frames only.
"""
from __future__ import annotations

from vehicle import frames

TEMPLATE = ('\n{"timestamp":%r,"imu":{"gyro":[%r,%r,%r],"accel_body":[%r,%r,%r]},'
            '"position":[%r,%r,%r],"velocity":[%r,%r,%r],"quaternion":[%r,%r,%r,%r]}\n')
"""repr of a float is its shortest round-trip text (Python floats only: the FLOAT backend's views)."""


def state_values(sim) -> tuple[float, ...]:
    """The 17 numbers of the answer for the state of t_k of a one-vehicle Simulation, in order."""
    return (sim.t_s, *frames.flu_to_frd(sim.rates_radps_flu), *frames.flu_to_frd(sim.specific_force_flu),
            *frames.enu_to_ned(sim.pos_enu_m), *frames.enu_to_ned(sim.vel_enu_mps),
            *frames.quat_enu_flu_to_ned_frd(sim.quat_wxyz_enu_flu))


def encode(values: tuple[float, ...]) -> bytes:
    return (TEMPLATE % values).encode("ascii")
