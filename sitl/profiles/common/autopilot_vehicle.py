"""What the autopilot profiles (PX4, ArduPilot) derive alike from the vehicle's numbers.

Motor command c in [0, 1] is the voltage V = Vmin + c (Vmax - Vmin). At steady state the motor
model dW/dt = -Am2 W^2 + Bm V gives W^2 = Bm V / Am2: thrust b W^2 is linear in V, hence in c,
until W reaches Wmax.
"""
from __future__ import annotations

import math

from vehicle import Params, hover_voltage_v
from vehicle.params import Airframe


def command_for_voltage(a: Airframe, volts_v: float) -> float:
    return (volts_v - a.vmin_v) / (a.vmax_v - a.vmin_v)


def hover_command(a: Airframe) -> float:
    """The command of the hover voltage V_h (0.127 for the paper's vehicle)."""
    return command_for_voltage(a, hover_voltage_v(a))


def saturation_command(a: Airframe) -> float:
    """The command whose steady rotor speed is Wmax (0.559)."""
    return command_for_voltage(a, a.motor_am2_per_rad * a.wmax_radps ** 2 / a.motor_bm_radps2_per_v)


def motor_time_constant_s(a: Airframe) -> float:
    """1 / (2 Am2 W_h): the time constant of rotor speed (and thrust) near hover (0.161 s)."""
    return 1.0 / (2.0 * a.motor_am2_per_rad * math.sqrt(a.mass_kg * a.gravity_mps2 / (4.0 * a.thrust_coeff_b)))


def thrust_at_full_command_n(a: Airframe) -> float:
    """b W^2 at command 1 on the linear steady-state model (b Bm (Vmax - Vmin) / Am2), N per rotor."""
    return a.thrust_coeff_b * a.motor_bm_radps2_per_v * (a.vmax_v - a.vmin_v) / a.motor_am2_per_rad


def at_rest_on_ground(p: Params) -> Params:
    """A vehicle that starts on the ground (INIT_Z <= 0) starts at rest on it: sunk by m g / k into
    the ground spring, so that the autopilot sees no settling bounce at boot."""
    x, y, z = p.initial.pos_enu_m
    if z > 0.0:
        return p
    a = p.airframe
    return p.replace("initial", pos_enu_m=(x, y, -a.mass_kg * a.gravity_mps2 / p.ground.stiffness_npm))
