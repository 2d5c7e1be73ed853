"""The quadrotor's equations of motion (MODEL.md sections 2-4), written once over state components.

State tuple, world frame ENU, body frame FLU:
    (x, y, z [m], vx, vy, vz [m/s], *attitude, p, q, r [rad/s], W1..W4 [rad/s])
with attitude the unit quaternion (qw, qx, qy, qz) (17 components) or the paper's Z-Y-X Euler
angles (phi, theta, psi) [rad] (16 components). Each component is a float (one vehicle) or an
(N,) numpy array (N vehicles); the same code serves both through a small `Backend` of the
elementwise functions the equations need.

Inputs: the motor drive Bm V_i [rad/s^2] of each rotor (V_i the voltage, already clamped to
[Vmin, Vmax]; `motor_drive` computes it once per frame) and the wind force F_w [N], ENU, which the
air applies to the vehicle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .mixer import mixer_matrix, rotor_layout
from .params import Params


@dataclass(frozen=True)
class Backend:
    """Elementwise functions for floats (`FLOAT`) or numpy arrays (`NUMPY`)."""

    sqrt: Callable
    maximum: Callable
    minimum: Callable
    sin: Callable
    cos: Callable
    tan: Callable


FLOAT = Backend(math.sqrt, max, min, math.sin, math.cos, math.tan)
NUMPY = Backend(np.sqrt, np.maximum, np.minimum, np.sin, np.cos, np.tan)


def attitude_size(form: str) -> int:
    return 4 if form == "quaternion" else 3


def _quat_kinematics(att, p, q, r, be):
    """Third column of R (body z in world) and qdot = 1/2 q * (0, p, q, r)."""
    w, x, y, z = att
    col = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
    rate = (-0.5 * (x * p + y * q + z * r),
            0.5 * (w * p + y * r - z * q),
            0.5 * (w * q + z * p - x * r),
            0.5 * (w * r + x * q - y * p))
    return col, rate


def _euler_kinematics(att, p, q, r, be):
    """Third column of Rz Ry Rx and the paper's Euler-rate equation (singular at theta = +-90 deg)."""
    phi, theta, psi = att
    cph, sph = be.cos(phi), be.sin(phi)
    cth, sth = be.cos(theta), be.sin(theta)
    cps, sps = be.cos(psi), be.sin(psi)
    col = (cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth)
    qs_rc = q * sph + r * cph
    rate = (p + qs_rc * sth / cth, q * cph - r * sph, qs_rc / cth)
    return col, rate


def motor_drive(params: Params, volts_v):
    """Bm V_i [rad/s^2] for the four clamped voltages: the input term of dW_i/dt = -Am2 W_i^2 + Bm V_i."""
    bm = params.airframe.motor_bm_radps2_per_v
    return tuple(bm * v for v in volts_v)


def _torque_mixer(mix) -> Callable:
    """torques(sq1, sq2, sq3, sq4) -> (U2, U3, U4), rows 2-4 of the mixer matrix, generated without
    its zero terms (the plus frame has two per row: a third of the batch cost of the mixer)."""
    rows = [" + ".join(f"{c!r} * sq{i + 1}" for i, c in enumerate(row) if c != 0.0) or "0.0 * sq1" for row in mix[1:]]
    ns: dict = {}
    exec(f"def torques(sq1, sq2, sq3, sq4):\n    return ({rows[0]}, {rows[1]}, {rows[2]})\n", ns)
    return ns["torques"]


def make_derivative(params: Params, be: Backend = FLOAT):
    """f(state, drive, force_enu) -> d(state)/dt for the airframe, ground and attitude form of params."""
    a, g = params.airframe, params.ground
    rotors = rotor_layout(a.frame, a.arm_length_m)
    torques = _torque_mixer(mixer_matrix(rotors, a.thrust_coeff_b, a.drag_coeff_d).tolist())
    s1, s2, s3, s4 = (float(r.spin) for r in rotors)
    b = a.thrust_coeff_b
    inv_m, grav = 1.0 / a.mass_kg, a.gravity_mps2
    ixx, iyy, izz, jr = a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2, a.rotor_inertia_kgm2
    i_yz, i_zx, i_xy = (iyy - izz) / ixx, (izz - ixx) / iyy, (ixx - iyy) / izz
    am2 = a.motor_am2_per_rad
    kinematics = _quat_kinematics if params.integration.attitude == "quaternion" else _euler_kinematics
    na = attitude_size(params.integration.attitude)
    ground = g.enabled
    k_g, c_g, mu, c_slide, c_rot = (g.stiffness_npm, g.damping_nspm, g.friction_mu,
                                    g.friction_viscous_nspm, g.rot_damping_nms)
    maximum, minimum, sqrt = be.maximum, be.minimum, be.sqrt

    def derivative(s, drive, force_enu):
        x, y, z, vx, vy, vz = s[:6]
        att = s[6:6 + na]
        p, q, r, w1, w2, w3, w4 = s[6 + na:]
        d1, d2, d3, d4 = drive
        fx, fy, fz = force_enu
        sq1, sq2, sq3, sq4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
        u1 = b * (sq1 + sq2 + sq3 + sq4)
        u2, u3, u4 = torques(sq1, sq2, sq3, sq4)
        wr = s1 * w1 + s2 * w2 + s3 * w3 + s4 * w4
        (c13, c23, c33), att_rate = kinematics(att, p, q, r, be)
        if ground:
            pen = maximum(-z, 0.0)
            touching = pen > 0.0
            fn = maximum(k_g * pen - c_g * vz * touching, 0.0)
            # friction per unit slip speed: viscous c_slide below the slip speed mu fn / c_slide,
            # Coulomb mu fn above it (bounded by c_slide, so that RK4 stays stable)
            fr = minimum(c_slide * touching, mu * fn / sqrt(vx * vx + vy * vy + 1e-12))
            fx = fx - fr * vx
            fy = fy - fr * vy
            fz = fz + fn
            damp = c_rot * touching
            u2 = u2 - damp * p
            u3 = u3 - damp * q
            u4 = u4 - damp * r
        return (vx, vy, vz,
                (c13 * u1 + fx) * inv_m,
                (c23 * u1 + fy) * inv_m,
                (c33 * u1 + fz) * inv_m - grav,
                *att_rate,
                i_yz * q * r + (u2 - jr * q * wr) / ixx,
                i_zx * p * r + (u3 + jr * p * wr) / iyy,
                i_xy * p * q + u4 / izz,
                d1 - am2 * sq1,
                d2 - am2 * sq2,
                d3 - am2 * sq3,
                d4 - am2 * sq4)

    return derivative
