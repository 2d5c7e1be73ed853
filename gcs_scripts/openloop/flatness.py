"""Differential-flatness feedforward: the motor voltages that make the model fly a reference.

The quadrotor is differentially flat in (position, yaw) (docs/model.md section 8). With yaw held at 0
and p_ref and its derivatives up to the snap from a reference (gcs_scripts.references):

1. thrust vector f = m (p'' + g e3) (N, ENU), U1 = |f|, body axis z_B = f / |f|;
2. attitude with yaw 0: R = Ry(theta) Rx(phi), so z_B = (cos phi sin theta, -sin phi, cos phi cos theta):
   theta = atan2(f_x, f_z), phi = atan2(-f_y, sqrt(f_x^2 + f_z^2)); their first and second time
   derivatives follow from f' = m p''' and f'' = m p'''' by the chain rule;
3. body rates (FLU) from the Euler-rate equation with psi' = 0: p = phi', q = theta' cos phi,
   r = -theta' sin phi, and their time derivatives;
4. torques from the rotational equation, gyroscopic term included:
   U2 = Ixx p' - (Iyy - Izz) q r + Jr q Wr, U3 = Iyy q' - (Izz - Ixx) p r - Jr p Wr,
   U4 = Izz r' - (Ixx - Iyy) p q, with Wr the net rotor speed, itself a function of the inputs:
   solved by fixed-point iteration (its loop gain is about Jr |omega| / (l b W): 1e-3 on the
   paper's references, 0.1 at 1 rad/s);
5. rotor speeds W_i = sqrt(W_i^2) from the inverse mixer of the airframe's frame;
6. voltages from the inverse motor model, per frame of the zero-order hold (see `frame_voltages`).

Limits (docs/model.md section 6) are checked, not bent: a reference that needs more than 12 deg of tilt,
a thrust outside [0.05, 2.5] m g or a rotor speed outside [0, Wmax] raises `LimitError` naming the
limit and the time. Voltages beyond [Vmin, Vmax] are clamped by the feedforward and counted.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicle import Params
from vehicle.mixer import rotor_layout, rotor_speeds_sq_from_inputs

MAX_TILT_RAD = math.radians(12.0)
U1_LIMITS_MG = (0.05, 2.5)
"""Thrust limits of the commands as multiples of the weight m g (docs/model.md section 6)."""
GYRO_ITERATIONS = 4


class LimitError(ValueError):
    """The reference asks for more than a limit of docs/model.md section 6 allows."""


@dataclass(frozen=True)
class FlatState:
    """What the model must do to follow the reference exactly, at times t_s (K,). World ENU, body FLU."""

    t_s: np.ndarray
    pos_enu_m: np.ndarray          # (K, 3)
    vel_enu_mps: np.ndarray        # (K, 3)
    euler_rad: np.ndarray          # (K, 3) roll, pitch, yaw (Z-Y-X)
    rates_radps_flu: np.ndarray    # (K, 3) p, q, r
    rates_dot_radps2_flu: np.ndarray  # (K, 3)
    inputs: np.ndarray             # (K, 4) U1 [N], U2, U3, U4 [N m]
    rotor_radps: np.ndarray        # (K, 4) in the frame's rotor order


def _atan2_derivatives(num, den, num1, den1, num2, den2):
    """angle = atan2(num, den) and its first two time derivatives, from those of num and den."""
    r2 = num * num + den * den
    n = den * num1 - num * den1
    n1 = den * num2 - num * den2          # the cross terms den1 num1 cancel
    r2_1 = 2.0 * (num * num1 + den * den1)
    return np.arctan2(num, den), n / r2, (n1 * r2 - n * r2_1) / (r2 * r2)


def flat_state(reference, params: Params, t_s) -> FlatState:
    """The exact state and inputs along `reference` at times t_s [s]; raises LimitError."""
    a = params.airframe
    m, g = a.mass_kg, a.gravity_mps2
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    pos, vel, acc, jerk, snap = reference.derivatives(t)
    f = m * (acc + np.array([0.0, 0.0, g]))
    f1, f2 = m * jerk, m * snap
    u1 = np.linalg.norm(f, axis=1)
    _check_limits(t, f, u1, m * g)

    # theta = atan2(fx, fz); phi = atan2(-fy, rho), rho = sqrt(fx^2 + fz^2)
    fx, fy, fz = f.T
    theta, theta1, theta2 = _atan2_derivatives(fx, fz, f1[:, 0], f1[:, 2], f2[:, 0], f2[:, 2])
    rho = np.hypot(fx, fz)
    rho1 = (fx * f1[:, 0] + fz * f1[:, 2]) / rho
    rho2 = (f1[:, 0] ** 2 + fx * f2[:, 0] + f1[:, 2] ** 2 + fz * f2[:, 2] - rho1 ** 2) / rho
    phi, phi1, phi2 = _atan2_derivatives(-fy, rho, -f1[:, 1], rho1, -f2[:, 1], rho2)

    cph, sph = np.cos(phi), np.sin(phi)
    p, q, r = phi1, theta1 * cph, -theta1 * sph
    p1 = phi2
    q1 = theta2 * cph - theta1 * phi1 * sph
    r1 = -theta2 * sph - theta1 * phi1 * cph

    ixx, iyy, izz, jr = a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2, a.rotor_inertia_kgm2
    rotors = rotor_layout(a.frame, a.arm_length_m)
    spin = np.array([rot.spin for rot in rotors], dtype=float)
    wr = np.zeros_like(u1)
    for _ in range(GYRO_ITERATIONS):
        u = np.stack([u1,
                      ixx * p1 - (iyy - izz) * q * r + jr * q * wr,
                      iyy * q1 - (izz - ixx) * p * r - jr * p * wr,
                      izz * r1 - (ixx - iyy) * p * q])
        w_sq = rotor_speeds_sq_from_inputs(rotors, a.thrust_coeff_b, a.drag_coeff_d, u)
        w = np.sqrt(np.maximum(w_sq, 0.0))
        wr = spin @ w
    _check_rotor_speeds(t, w_sq, a.wmax_radps)
    return FlatState(t, pos, vel, np.stack([phi, theta, np.zeros_like(phi)], axis=1),
                     np.stack([p, q, r], axis=1), np.stack([p1, q1, r1], axis=1), u.T, w.T)


def _check_limits(t, f, u1, weight_n):
    tilt = np.arccos(np.clip(f[:, 2] / u1, -1.0, 1.0))
    bad = np.flatnonzero(tilt > MAX_TILT_RAD)
    if bad.size:
        k = bad[np.argmax(tilt[bad])]
        raise LimitError(f"the reference needs {math.degrees(tilt[k]):.2f} deg of tilt at t = {t[k]:.2f} s, "
                         f"above the {math.degrees(MAX_TILT_RAD):.0f} deg limit")
    lo, hi = (k * weight_n for k in U1_LIMITS_MG)
    bad = np.flatnonzero((u1 < lo) | (u1 > hi))
    if bad.size:
        k = bad[0]
        raise LimitError(f"the reference needs a thrust of {u1[k] / weight_n:.3f} m g at t = {t[k]:.2f} s, "
                         f"outside the limits {U1_LIMITS_MG[0]}..{U1_LIMITS_MG[1]} m g")


def _check_rotor_speeds(t, w_sq, wmax_radps):
    """w_sq (4, K): each rotor's W^2 must lie in [0, Wmax^2]."""
    bad = np.argwhere((w_sq < 0.0) | (w_sq > wmax_radps ** 2))
    if bad.size:
        i, k = bad[0]
        speed = f"{np.sqrt(w_sq[i, k]):.1f} rad/s" if w_sq[i, k] >= 0 else f"W^2 = {w_sq[i, k]:.3g} (rad/s)^2"
        raise LimitError(f"the reference needs rotor {i + 1} at {speed} at t = {t[k]:.2f} s, "
                         f"outside [0, {wmax_radps:g}] rad/s")
