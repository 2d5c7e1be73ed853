"""The physics' answer to a servo packet: one JSON object as ArduPilot's parser reads it, framed
"\\n{...}\\n", no spaces (its parser expects a value right after each ':' and ',').

timestamp: sim time, s; imu.gyro: body rates, rad/s, FRD; imu.accel_body: the specific force,
m/s^2, FRD ((0, 0, -g) at rest, level); position: m, NED from home; velocity: m/s, NED;
quaternion: (w, x, y, z), NED <- FRD. Frames through vehicle.frames only.
"""
from __future__ import annotations

import struct

from vehicle import frames

AS_STORED = struct.Struct("<d6f3d7f")
"""The 17 numbers as ArduPilot's JSON backend stores them (SIM_JSON's keytable): timestamp and
position double (atof, sscanf "%lf"), gyro, accel_body, velocity and quaternion float (sscanf "%f")."""

TEMPLATE = ('\n{"timestamp":%r,"imu":{"gyro":[%.9g,%.9g,%.9g],"accel_body":[%.9g,%.9g,%.9g]},'
            '"position":[%r,%r,%r],"velocity":[%.9g,%.9g,%.9g],"quaternion":[%.9g,%.9g,%.9g,%.9g]}\n')
"""A double as repr writes it, its shortest round-trip text; a float as its float32 value's 9
significant digits, which read back as that float32 exactly (a third of repr's cost)."""


def state_values(sim) -> tuple[float, ...]:
    """The 17 numbers of the answer for the state of t_k of a one-vehicle Simulation, in order."""
    return (sim.t_s, *frames.flu_to_frd(sim.rates_radps_flu), *frames.flu_to_frd(sim.specific_force_flu),
            *frames.enu_to_ned(sim.pos_enu_m), *frames.enu_to_ned(sim.vel_enu_mps),
            *frames.quat_enu_flu_to_ned_frd(sim.quat_wxyz_enu_flu))


def encode(values: tuple[float, ...]) -> bytes:
    """The answer's text of the 17 numbers (Python floats), each as ArduPilot stores it (AS_STORED:
    the floats rounded to float32 here, as its parser rounds them). Every value lies within
    float32's range: the core holds a vehicle whose state leaves it (sitl.core.STATE_LIMIT)."""
    return (TEMPLATE % AS_STORED.unpack(AS_STORED.pack(*values))).encode("ascii")
