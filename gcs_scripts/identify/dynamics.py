"""The frame map the SITL integrates (docs/model.md sections 2-5), vectorised over K frames.

Above the ground and with the paper's model, the rotor speeds W (rad/s) obey dW/dt = -Am2 W^2 +
Bm V by themselves, the body rates omega = (p, q, r) (rad/s, FLU) depend only on omega and W, the
attitude q (w, x, y, z, ENU<-FLU) on q and omega, and the velocity (m/s, ENU) on q and W through
b/m. So one RK4 frame of the subsystem (q, omega, W) started from a logged state is exactly the
SITL's step of those components, and the velocity's increment over the frame is affine in b/m:

    v(t_k+1) - v(t_k) = (b/m) Phi_k - g dt e3 (+ the wind's impulse / m),

Phi_k the RK4 sum of R e3 sum_i W_i^2 over the frame's stages. Nothing here is a finite difference.
Parameters are the groups motion can see (`ROTATION`); the rotor geometry is the frame's with a
unit arm (vehicle.mixer), so that l b appears as one group.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle.mixer import rotor_layout

ROTATION = ("lb_ixx", "lb_iyy", "d_izz", "jr_ixx", "jr_iyy", "iyz_ixx", "izx_iyy", "ixy_izz")
"""The rotation groups: l b / Ixx, l b / Iyy, d / Izz [rad/s^2 per (rad/s)^2], Jr / Ixx, Jr / Iyy [1],
(Iyy - Izz) / Ixx, (Izz - Ixx) / Iyy, (Ixx - Iyy) / Izz [1]; l b and d in a unit-arm geometry."""


@dataclass(frozen=True)
class Geometry:
    """Per rotor (wire order): roll arm y_i / l, pitch arm -x_i / l, yaw sign -s_i, spin s_i."""

    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    spin: np.ndarray


def geometry(frame: str) -> Geometry:
    rotors = rotor_layout(frame, 1.0)
    arr = lambda f: np.array([f(r) for r in rotors], dtype=float)
    return Geometry(arr(lambda r: r.y_m), arr(lambda r: -r.x_m), arr(lambda r: -r.spin), arr(lambda r: r.spin))


def motor_frame(w, volts, am2: float, bm: float, dt: float, substeps: int = 1):
    """Rotor speeds after one frame of RK4 (substeps equal steps, each followed by W >= 0), from
    speeds w [rad/s] and held voltages [V], arrays of any equal shape."""
    h = dt / substeps
    drive = bm * volts
    for _ in range(substeps):
        k1 = drive - am2 * w * w
        x = w + 0.5 * h * k1
        k2 = drive - am2 * x * x
        x = w + 0.5 * h * k2
        k3 = drive - am2 * x * x
        x = w + h * k3
        k4 = drive - am2 * x * x
        w = np.maximum(w + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), 0.0)
    return w


def _derivative(quat, omega, w, drive, am2, theta, geo: Geometry):
    """(dq/dt (4, K), domega/dt (3, K), dW/dt (4, K), R e3 sum W^2 (3, K)) of the subsystem."""
    c1, c2, c3, j1, j2, a1, a2, a3 = theta
    qw, qx, qy, qz = quat
    p, q, r = omega
    sq = w * w
    wr = geo.spin @ w
    domega = np.stack([a1 * q * r + c1 * (geo.roll @ sq) - j1 * q * wr,
                       a2 * p * r + c2 * (geo.pitch @ sq) + j2 * p * wr,
                       a3 * p * q + c3 * (geo.yaw @ sq)])
    dquat = 0.5 * np.stack([-(qx * p + qy * q + qz * r), qw * p + qy * r - qz * q,
                            qw * q + qz * p - qx * r, qw * r + qx * q - qy * p])
    total = sq.sum(axis=0)
    thrust = np.stack([2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)]) * total
    return dquat, domega, drive - am2 * sq, thrust


def body_frame(quat, omega, w, volts, motor: tuple[float, float], theta, geo: Geometry, dt: float,
               substeps: int = 1):
    """One frame of RK4 of (q, omega, W) from the logged state of t_k (quat (4, K), omega (3, K),
    w (4, K)) under the held voltages (4, K): (quat, omega, W) of t_k+1 and Phi (3, K) [(rad/s)^2 s],
    the thrust direction times sum W^2 integrated by the same RK4 (so that delta v = (b/m) Phi - g dt e3)."""
    am2, bm = motor
    drive = bm * volts
    h = dt / substeps
    phi = np.zeros((3, quat.shape[1]))
    for _ in range(substeps):
        k = [_derivative(quat, omega, w, drive, am2, theta, geo)]
        for c in (0.5 * h, 0.5 * h, h):
            dq, dw, dr, _ = k[-1]
            k.append(_derivative(quat + c * dq, omega + c * dw, w + c * dr, drive, am2, theta, geo))
        comb = [h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]) for i in range(4)]
        quat = quat + comb[0]
        quat = quat / np.sqrt((quat * quat).sum(axis=0))
        omega = omega + comb[1]
        w = np.maximum(w + comb[2], 0.0)
        phi = phi + comb[3]
    return quat, omega, w, phi
