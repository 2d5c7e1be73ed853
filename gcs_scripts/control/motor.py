"""The motor model over one frame, closed form, and its inversion (docs/control.md section 4).

dW/dt = -Am2 W^2 + c with the drive c = Bm V held over a frame of T seconds has the solution

    W(T) = (W0 + s g) / (1 + W0 g),    s = c / Am2,    g = T Am2 phi((Am2 T)^2 s),

phi(X) = tanh(sqrt X) / sqrt X (tan(sqrt -X) / sqrt -X for X < 0; s is the square of the steady
speed, negative for a negative drive; phi(0) = 1 gives the unpowered spin-down W0 / (1 + Am2 W0 T)).
The impulse of the squared speed is exact too: integral of W^2 dt = (c T - (W(T) - W0)) / Am2.
`drive_for_speed` inverts W(T) for c by Newton's method in s. Only arithmetic (phi by its
continued fraction), on floats or numpy arrays alike, so one vehicle and a batch give the same
bits; `per_rotor` and `rotor_sum` run a batch's rotors in one call on (rotors, N) arrays. Speeds in rad/s,
drives in rad/s^2, T in s.
"""
from __future__ import annotations

import numpy as np

NEWTON_ITERATIONS = 3
"""From the midpoint guess, 3 Newton steps reach float64 precision for any |W1 - W0| <= 150 rad/s (tested)."""


def _phi(x):
    """phi(X) = 1 / (1 + X / (3 + X / (5 + ...))), six levels: float64-exact for |X| <= 0.05 (X is
    0.004 at Wmax, -0.02 for a wanted -50 V)."""
    return 1.0 / (1.0 + x / (3.0 + x / (5.0 + x / (7.0 + x / (9.0 + x / (11.0 + x / 13.0))))))


def speed_after(w0_radps, drive, am2, t_s):
    """W(T) [rad/s] for W(0) = w0 and the drive c = Bm V [rad/s^2] held over t_s."""
    at = am2 * t_s
    phi = _phi(at * at * (drive / am2))
    g = at * phi
    return (w0_radps + (drive / am2) * g) / (1.0 + w0_radps * g)


def drive_for_speed(w0_radps, w1_radps, am2, t_s):
    """The drive c = Bm V [rad/s^2] that takes the rotor from w0 to w1 [rad/s] in t_s (negative
    where the unpowered spin-down is too slow: a voltage below 0 the vehicle will clamp)."""
    at = am2 * t_s
    at2 = at * at
    at3 = at2 * at
    mid = 0.5 * (w0_radps + w1_radps)
    s = mid * mid + (w1_radps - w0_radps) / at      # the inverse motor model at the midpoint
    for _ in range(NEWTON_ITERATIONS):
        x = at2 * s
        g = at * _phi(x)
        dg = at3 * (-1.0 / 3.0 + x * (4.0 / 15.0 - x * (17.0 / 105.0)))   # dphi/dX to O(X^3), enough for Newton
        den = 1.0 + w0_radps * g
        num = w0_radps + s * g
        df = ((g + s * dg) * den - num * w0_radps * dg) / (den * den)
        s = s - (num / den - w1_radps) / df
    return am2 * s


def _stacked(a):
    """A batch's per-rotor values as one (rotors, N) array (given so, or as one (N,) array per
    rotor), or None for one vehicle's floats."""
    if isinstance(a, np.ndarray) and a.ndim == 2:
        return a
    return np.stack(a) if isinstance(a[0], np.ndarray) else None


def per_rotor(fn, a, b, *constants):
    """(fn(a_i, b_i, *constants) for the rotors i): rotor by rotor on floats (a tuple); on a batch
    in one call on the (rotors, N) arrays (the result one such array, a row per rotor): elementwise
    arithmetic, the same bits, a quarter of the numpy calls."""
    rows = _stacked(a)
    if rows is not None:
        return fn(rows, _stacked(b), *constants)
    return tuple(fn(ai, bi, *constants) for ai, bi in zip(a, b))


def rotor_sum(fn, a, b, c, *constants):
    """0.0 + fn(a_1, b_1, c_1, *constants) + fn(a_2, ...) + ..., the rotors in order: on a batch fn
    runs once on the (rotors, N) arrays and the rows are added in the same order (the same bits)."""
    rows = _stacked(a)
    if rows is not None:
        terms = fn(rows, _stacked(b), _stacked(c), *constants)
    else:
        terms = [fn(ai, bi, ci, *constants) for ai, bi, ci in zip(a, b, c)]
    total = 0.0
    for term in terms:
        total = total + term
    return total


def squared_speed_impulse(w0_radps, w1_radps, drive, am2, t_s):
    """Integral of W^2 dt [(rad/s)^2 s] over a frame that took a rotor from w0 to w1 under the drive c."""
    return (drive * t_s - (w1_radps - w0_radps)) / am2
