"""A LiPo pack feeding the motors (docs/model.md section 15), written once for floats and arrays.

Open-circuit voltage per cell against state of charge (soc, 0..1) from the table OCV_CELL_V,
linear between its points and held at its ends; the pack of n cells in series has

    OCV(soc) = n ocv_cell(soc),     V_term = OCV - I R,     dsoc/dt = -I / (3600 C),

C the capacity in Ah. The motors draw the electrical power P = sum_i d W_i^3 / eta (the rotor drag
torque d W^2 times the speed, over the efficiency eta), so I solves R I^2 - OCV I + P = 0:

    I = 2 P / (OCV + sqrt(OCV^2 - 4 R P))

(the root that tends to P / OCV as R -> 0; past the pack's maximum power OCV^2 / (4 R) the root
is held at OCV / (2 R)). With the battery on, the controls are duty cycles: V_i = c_i V_term,
clamped to [Vmin, Vmax].
"""
from __future__ import annotations

import bisect

import numpy as np

from .params import Battery

SOC_POINTS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
OCV_CELL_V = (3.27, 3.61, 3.70, 3.74, 3.78, 3.82, 3.87, 3.92, 3.99, 4.08, 4.20)
"""A typical LiPo cell's rest open-circuit voltage at soc 0, 0.1, ..., 1 (4.20 V full, 3.27 V empty;
docs/model.md section 15 gives the source)."""


def segments(soc_points, volts):
    slopes = tuple((v1 - v0) / (s1 - s0) for s0, s1, v0, v1 in zip(soc_points, soc_points[1:], volts, volts[1:]))
    return slopes


def make_ocv(p: Battery, batch: bool):
    """ocv(soc) -> the pack's open-circuit voltage, V: n cells times the table, linear between
    points, held at the ends. The same operations for a float and for an (N,) array (numpy's
    interp: y_j + s_j (soc - x_j), s_j = (y_j+1 - y_j) / (x_j+1 - x_j), the ends held, so a batch
    member equals its single run bit for bit; tests/test_physics_fast.py)."""
    xs, n = SOC_POINTS, float(p.cells)
    ys = tuple(n * v for v in OCV_CELL_V)
    slopes = segments(xs, ys)
    last = len(xs) - 2
    if not batch:
        def ocv(soc):
            if soc <= 0.0:
                return ys[0]
            if soc >= 1.0:
                return ys[-1]
            j = min(bisect.bisect_right(xs, soc) - 1, last)
            return ys[j] + slopes[j] * (soc - xs[j])
        return ocv
    ax, ay = np.array(xs), np.array(ys)
    return lambda soc: np.interp(soc, ax, ay)


def make_current(p: Battery, be):
    """current(ocv, power) -> I [A] drawn from a pack of open-circuit voltage ocv [V] by the
    electrical power `power` [W] (see the module docstring); terminal voltage ocv - I R."""
    r = p.r_int_ohm
    sqrt, maximum, minimum = be.sqrt, be.maximum, be.minimum
    if r == 0.0:
        return lambda ocv, power: power / ocv
    quarter_g = 0.25 / r

    def current(ocv, power):
        power = minimum(power, quarter_g * ocv * ocv)  # at most the pack's maximum power OCV^2 / (4 R)
        return 2.0 * power / (ocv + sqrt(maximum(ocv * ocv - 4.0 * r * power, 0.0)))
    return current


def soc_rate_per_a(p: Battery) -> float:
    """dsoc/dt per ampere drawn: -1 / (3600 C[Ah]) = -1 / (3.6 C[mAh]), 1/(A s)."""
    return -1.0 / (3.6 * p.capacity_mah)


def consumed_mah(p: Battery, soc):
    """Charge drawn since the reset (soc_init), mAh."""
    return (p.soc_init - soc) * p.capacity_mah
