"""The reference controller: flatness feedforward, a position loop with an external-force observer,
geometric attitude control on SO(3) and a rotor-speed inner loop that inverts the motor model over
one frame (docs/control.md explains the structure and derives the gains).

Per frame k (t_k, frame T = dt):
1. rotor speeds at t_k: the state's, carried forward through this controller's own (clamped)
   voltages over any frames the state lags behind t_k (closed-form motor solution);
2. force observer (gcs_scripts.control.observer) over the last pair of consecutive states;
3. position loop: a = a_ref - Kp e_p - Kd e_v, force f = m (a + g e3) - F_hat, thrust U1 = f . z_B;
   the feedforward (a, jerk, snap of the reference) taken at the frame's end by Taylor;
4. attitude: R_d from f and the reference yaw (Z-Y-X: x_d orthogonal to y_C), omega_d and alpha_d
   from jerk and snap (differential flatness); Lee's geometric law
   alpha = -w_a^2 e_R - 2 zeta_a w_a e_w - w x w_d + alpha_d with e_R = vee(R_d^T R - R^T R_d) / 2,
   torques U2..U4 = J alpha + w x J w + the rotor gyroscopic term;
5. rotors: W_i^2 from the inverse mixer, the voltage that takes each rotor from its speed to W_i
   at the frame's end (gcs_scripts.control.motor; a batch's four rotors in one call, as the rows
   of (rotors, N) arrays from the inverse mixer on), returned unclamped (the vehicle clamps).
Every step is arithmetic and sqrt on floats or (N,) arrays alike: one vehicle and a batch member
get the same bits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicle import Params
from vehicle.mixer import mixer_matrix, rotor_layout
from vehicle.model import FLOAT, NUMPY

from .motor import drive_for_speed, per_rotor, speed_after
from .observer import ForceObserver


FEEDBACK_LIMIT_MPS2 = 0.5
"""The position loop's feedback acceleration is scaled down to at most this (a 3 deg tilt): a larger
step of tilt asks the rotors to slow faster than they can spin down unpowered."""


@dataclass(frozen=True)
class Gains:
    """Loop bandwidths [rad/s] and damping ratios (docs/control.md section 3)."""

    position_radps: float = 6.0
    position_damping: float = 1.0
    attitude_radps: float = 30.0
    attitude_damping: float = 1.0
    observer_radps: float = 100.0


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _taylor(r, lead_s):
    """(acc, jerk, snap) of a FlatOutput carried lead_s ahead, ENU."""
    h2 = 0.5 * lead_s * lead_s
    (a0, a1, a2), (j0, j1, j2), snap = r.acc_enu_mps2, r.jerk_enu_mps3, r.snap_enu_mps4
    s0, s1, s2 = snap
    return ((a0 + lead_s * j0 + h2 * s0, a1 + lead_s * j1 + h2 * s1, a2 + lead_s * j2 + h2 * s2),
            (j0 + lead_s * s0, j1 + lead_s * s1, j2 + lead_s * s2), snap)


class GeometricController:
    def __init__(self, params: Params, gains: Gains = Gains()):
        a = params.airframe
        self.params, self.gains = params, gains
        self.dt_s = params.integration.dt_s
        self._dt_us = round(self.dt_s * 1e6)
        rotors = rotor_layout(a.frame, a.arm_length_m)
        self._spin = tuple(float(r.spin) for r in rotors)
        self._inverse_mixer = tuple(map(tuple, np.linalg.inv(mixer_matrix(rotors, a.thrust_coeff_b,
                                                                          a.drag_coeff_d)).tolist()))
        self._inverse_mixer_columns = tuple(np.array(self._inverse_mixer)[:, j:j + 1] for j in range(4))
        """The inverse mixer's columns as (rotors, 1) arrays: a batch's rotor targets in one expression."""
        self._kp = gains.position_radps ** 2
        self._kd = 2.0 * gains.position_damping * gains.position_radps
        self._kr = gains.attitude_radps ** 2
        self._kw = 2.0 * gains.attitude_damping * gains.attitude_radps
        self._motor = (a.motor_am2_per_rad, a.motor_bm_radps2_per_v, a.vmin_v, a.vmax_v)
        self.observer = ForceObserver(params, gains.observer_radps)
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self._previous = None           # the last state seen
        self._applied = {}              # t_us of a frame -> the voltages it got (clamped), V

    def update(self, t_s, state, reference):
        """Four motor voltages [V] for the frame starting at t_s."""
        be = FLOAT if isinstance(state.pos_enu_m[0], float) else NUMPY
        prev = self._previous
        if prev is not None and state.t_us - prev.t_us == self._dt_us:
            self.observer.update(prev, state)
        self._previous = state
        t_us = round(t_s * 1e6)
        w_now = self._rotors_at(state, t_us)
        acc, jerk, snap = _taylor(reference, self.dt_s)
        force = self._force_enu(state, reference, acc, be)
        yaw = reference.yaw_rad
        x_c, y_c = (math.cos(yaw), math.sin(yaw), 0.0), (-math.sin(yaw), math.cos(yaw), 0.0)
        x_d, y_d, z_d, f_norm = _desired_axes(force, y_c, be)
        body = _body_axes(state.quat_wxyz_enu_flu)
        u2, u3, u4 = self._torques(state, reference, jerk, snap, (x_c, y_c), (x_d, y_d, z_d), f_norm, body, w_now, be)
        am2, bm, vmin, vmax = self._motor
        dt, sqrt, lo, hi = self.dt_s, be.sqrt, be.maximum, be.minimum
        u1 = _dot(force, body[2])
        if be is NUMPY:     # the rotors as the rows of (rotors, N) arrays: each element the same sums
            m1, m2, m3, m4 = self._inverse_mixer_columns
            volts_rows = per_rotor(drive_for_speed, w_now, sqrt(lo(m1 * u1 + m2 * u2 + m3 * u3 + m4 * u4, 0.0)),
                                   am2, dt) / bm
            volts, applied = tuple(volts_rows), hi(lo(volts_rows, vmin), vmax)
        else:
            targets = tuple(sqrt(lo(m1 * u1 + m2 * u2 + m3 * u3 + m4 * u4, 0.0)) for m1, m2, m3, m4 in self._inverse_mixer)
            volts = tuple(d / bm for d in per_rotor(drive_for_speed, w_now, targets, am2, dt))
            applied = tuple(hi(lo(v, vmin), vmax) for v in volts)
        self._applied[t_us] = applied
        self._applied.pop(t_us - 4 * self._dt_us, None)
        return volts

    # --- the steps ----------------------------------------------------------------------------

    def _rotors_at(self, state, t_us: int):
        """Rotor speeds [rad/s] at t_us: the state's, carried through the voltages applied since."""
        am2, bm, _, _ = self._motor
        w, k_us = state.rotor_radps, state.t_us
        while k_us < t_us and k_us in self._applied:
            w = per_rotor(speed_after, w, tuple(bm * v for v in self._applied[k_us]), am2, self.dt_s)
            k_us += self._dt_us
        return w

    def _force_enu(self, state, r, acc, be):
        """The force the rotors must make at the frame's end, N, ENU: PD on the position error
        around the reference acceleration (acc, at the frame's end), minus the observed external force."""
        a = self.params.airframe
        m, g = a.mass_kg, a.gravity_mps2
        kp, kd, (f0, f1, f2) = self._kp, self._kd, self.observer.force_enu_n
        (x, y, z), (vx, vy, vz) = state.pos_enu_m, state.vel_enu_mps
        (rx, ry, rz), (rvx, rvy, rvz) = r.pos_enu_m, r.vel_enu_mps
        b0, b1, b2 = -kp * (x - rx) - kd * (vx - rvx), -kp * (y - ry) - kd * (vy - rvy), -kp * (z - rz) - kd * (vz - rvz)
        scale = FEEDBACK_LIMIT_MPS2 / be.maximum(be.sqrt(b0 * b0 + b1 * b1 + b2 * b2), FEEDBACK_LIMIT_MPS2)
        return (m * (acc[0] + scale * b0 + 0.0) - f0, m * (acc[1] + scale * b1 + 0.0) - f1,
                m * (acc[2] + scale * b2 + g) - f2)

    def _torques(self, state, r, jerk, snap, yaw_axes, desired, f_norm, body, w_now, be):
        """U2, U3, U4 [N m]: the geometric attitude law with the flatness feedforward."""
        a = self.params.airframe
        x_c, y_c = yaw_axes
        x_d, y_d, z_d = desired
        c = f_norm / a.mass_kg                       # specific thrust wanted, m/s^2
        c1 = _dot(z_d, jerk)
        h = ((jerk[0] - c1 * z_d[0]) / c, (jerk[1] - c1 * z_d[1]) / c, (jerk[2] - c1 * z_d[2]) / c)
        p_d, q_d = -_dot(h, y_d), _dot(h, x_d)
        yaw1, yaw2 = r.yaw_rate_radps, r.yaw_acc_radps2
        yc_z, xc_x = _dot(y_c, z_d), _dot(x_c, x_d)
        n = 1.0 / be.sqrt(1.0 - yc_z * yc_z)
        r_d = (yaw1 * xc_x + q_d * yc_z) * n
        ay = (_dot(x_d, snap) - 2.0 * c1 * q_d) / c - p_d * r_d
        ax = -(_dot(y_d, snap) + 2.0 * c1 * p_d) / c + q_d * r_d
        az = (2.0 * yaw1 * r_d * _dot(x_c, y_d) - 2.0 * yaw1 * q_d * _dot(x_c, z_d) - p_d * q_d * _dot(y_c, y_d)
              - p_d * r_d * yc_z + ay * yc_z + yaw2 * xc_x) * n
        b1, b2, b3 = body
        omega_w = (p_d * x_d[0] + q_d * y_d[0] + r_d * z_d[0], p_d * x_d[1] + q_d * y_d[1] + r_d * z_d[1],
                   p_d * x_d[2] + q_d * y_d[2] + r_d * z_d[2])
        alpha_w = (ax * x_d[0] + ay * y_d[0] + az * z_d[0], ax * x_d[1] + ay * y_d[1] + az * z_d[1],
                   ax * x_d[2] + ay * y_d[2] + az * z_d[2])
        w_d = (_dot(b1, omega_w), _dot(b2, omega_w), _dot(b3, omega_w))
        # M_ij = d_i . b_j; e_R = vee(M - M^T) / 2
        e_r = (0.5 * (_dot(z_d, b2) - _dot(y_d, b3)),
               0.5 * (_dot(x_d, b3) - _dot(z_d, b1)),
               0.5 * (_dot(y_d, b1) - _dot(x_d, b2)))
        p, q, rr = w = state.rates_radps_flu
        w_x_wd = _cross(w, w_d)
        kr, kw = self._kr, self._kw
        alpha = (-kr * e_r[0] - kw * (p - w_d[0]) - w_x_wd[0] + _dot(b1, alpha_w),
                 -kr * e_r[1] - kw * (q - w_d[1]) - w_x_wd[1] + _dot(b2, alpha_w),
                 -kr * e_r[2] - kw * (rr - w_d[2]) - w_x_wd[2] + _dot(b3, alpha_w))
        ixx, iyy, izz, jr = a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2, a.rotor_inertia_kgm2
        s1, s2, s3, s4 = self._spin
        wr = s1 * w_now[0] + s2 * w_now[1] + s3 * w_now[2] + s4 * w_now[3]
        return (ixx * alpha[0] - (iyy - izz) * q * rr + jr * q * wr,
                iyy * alpha[1] - (izz - ixx) * p * rr - jr * p * wr,
                izz * alpha[2] - (ixx - iyy) * p * q)


def _desired_axes(force, y_c, be):
    """(x_d, y_d, z_d, |f|): z_d along f, x_d orthogonal to y_C = (-sin yaw, cos yaw, 0)."""
    f_norm = be.sqrt(_dot(force, force))
    z_d = (force[0] / f_norm, force[1] / f_norm, force[2] / f_norm)
    x = _cross(y_c, z_d)
    x_norm = be.sqrt(_dot(x, x))
    x_d = (x[0] / x_norm, x[1] / x_norm, x[2] / x_norm)
    return x_d, _cross(z_d, x_d), z_d, f_norm


def _body_axes(q):
    """The columns of R(q), body FLU axes in ENU."""
    w, x, y, z = q
    return ((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)),
            (2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)),
            (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)))
