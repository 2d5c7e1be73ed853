"""Ground effect: the rotors' thrust gain near the ground (docs/model.md section 16).

Cheeseman and Bennett (1955), a rotor of radius R whose plane is z_r above the ground:

    T / T_inf = 1 / (1 - (R / (4 z_r))^2),     z_r = z + rotor_height,

capped at max_gain (the formula diverges at z_r = R / 4): for z_r below
z_cap = R / (4 sqrt(1 - 1 / max_gain)) the gain is max_gain. It multiplies every rotor's thrust
(so U1, U2 and U3; the drag torques U4 are unchanged), all rotors taken at the centre of mass's
height. The template interface: `make_gain(params, be)` -> gain(z_m).
"""
from __future__ import annotations

import math

from .params import Params


def z_cap_m(params: Params) -> float:
    g = params.ground_effect
    return g.rotor_radius_m / (4.0 * math.sqrt(1.0 - 1.0 / g.max_gain))


def gain_closed_form(params: Params, z_m: float) -> float:
    """T / T_inf at the centre-of-mass height z_m (floats; the oracle of the tests)."""
    g = params.ground_effect
    zr = max(z_m + g.rotor_height_m, z_cap_m(params))
    return 1.0 / (1.0 - (g.rotor_radius_m / (4.0 * zr)) ** 2)


def make_gain(params: Params, be):
    g = params.ground_effect
    quarter_r, offset, z_cap = 0.25 * g.rotor_radius_m, g.rotor_height_m, z_cap_m(params)
    maximum = be.maximum

    def gain(z_m):
        x = quarter_r / maximum(z_m + offset, z_cap)
        return 1.0 / (1.0 - x * x)

    return gain
