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
   at the frame's end (gcs_scripts.control.motor), returned unclamped (the vehicle clamps).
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

from .motor import drive_for_speed, speed_after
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
    acc = tuple(a + lead_s * j + h2 * s for a, j, s in zip(r.acc_enu_mps2, r.jerk_enu_mps3, r.snap_enu_mps4))
    jerk = tuple(j + lead_s * s for j, s in zip(r.jerk_enu_mps3, r.snap_enu_mps4))
    return acc, jerk, r.snap_enu_mps4


class GeometricController:
    def __init__(self, params: Params, gains: Gains = Gains()):
        a = params.airframe
        self.params, self.gains = params, gains
        self.dt_s = params.integration.dt_s
        self._dt_us = round(self.dt_s * 1e6)
        rotors = rotor_layout(a.frame, a.arm_length_m)
        self._spin = tuple(float(r.spin) for r in rotors)
        self._inverse_mixer = np.linalg.inv(mixer_matrix(rotors, a.thrust_coeff_b, a.drag_coeff_d)).tolist()
        self._kp = gains.position_radps ** 2
        self._kd = 2.0 * gains.position_damping * gains.position_radps
        self._kr = gains.attitude_radps ** 2
        self._kw = 2.0 * gains.attitude_damping * gains.attitude_radps
        self.observer = ForceObserver(params, gains.observer_radps)
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self._previous = None           # the last state seen
        self._applied = {}              # t_us of a frame -> the voltages it got (clamped), V

    def update(self, t_s, state, reference):
        """Four motor voltages [V] for the frame starting at t_s."""
        be = FLOAT if isinstance(state.pos_enu_m[0], float) else NUMPY
        a = self.params.airframe
        prev = self._previous
        if prev is not None and state.t_us - prev.t_us == self._dt_us:
            self.observer.update(prev, state)
        self._previous = state
        w_now = self._rotors_at(state, round(t_s * 1e6))
        force = self._force_enu(state, reference)
        x_d, y_d, z_d, f_norm = self._desired_axes(force, reference.yaw_rad, be)
        quat = state.quat_wxyz_enu_flu
        b1, b2, b3 = _body_axes(quat)
        u1 = _dot(force, b3)
        torques = self._torques(state, reference, (x_d, y_d, z_d), f_norm, (b1, b2, b3), w_now, be)
        targets = self._rotor_targets((u1, *torques), be)
        drives = [drive_for_speed(w, target, a.motor_am2_per_rad, self.dt_s) for w, target in zip(w_now, targets)]
        volts = tuple(d / a.motor_bm_radps2_per_v for d in drives)
        self._applied[round(t_s * 1e6)] = tuple(be.minimum(be.maximum(v, a.vmin_v), a.vmax_v) for v in volts)
        self._applied.pop(round(t_s * 1e6) - 4 * self._dt_us, None)
        return volts

    # --- the steps ----------------------------------------------------------------------------

    def _rotors_at(self, state, t_us: int):
        """Rotor speeds [rad/s] at t_us: the state's, carried through the voltages applied since."""
        a = self.params.airframe
        w, k_us = state.rotor_radps, state.t_us
        while k_us < t_us and k_us in self._applied:
            w = tuple(speed_after(wi, a.motor_bm_radps2_per_v * v, a.motor_am2_per_rad, self.dt_s)
                      for wi, v in zip(w, self._applied[k_us]))
            k_us += self._dt_us
        return w

    def _force_enu(self, state, r):
        """The force the rotors must make at the frame's end, N, ENU: PD on the position error
        around the reference acceleration, minus the observed external force."""
        acc, _, _ = _taylor(r, self.dt_s)
        m, g = self.params.airframe.mass_kg, self.params.airframe.gravity_mps2
        kp, kd, fe = self._kp, self._kd, self.observer.force_enu_n
        fb = tuple(-kp * (state.pos_enu_m[i] - r.pos_enu_m[i]) - kd * (state.vel_enu_mps[i] - r.vel_enu_mps[i])
                   for i in range(3))
        be = FLOAT if isinstance(fb[0], float) else NUMPY
        scale = FEEDBACK_LIMIT_MPS2 / be.maximum(be.sqrt(_dot(fb, fb)), FEEDBACK_LIMIT_MPS2)
        return tuple(m * (acc[i] + scale * fb[i] + (g if i == 2 else 0.0)) - fe[i] for i in range(3))

    @staticmethod
    def _desired_axes(force, yaw_rad, be):
        """(x_d, y_d, z_d, |f|): z_d along f, x_d orthogonal to y_C = (-sin yaw, cos yaw, 0)."""
        f_norm = be.sqrt(_dot(force, force))
        z_d = tuple(f / f_norm for f in force)
        y_c = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
        x = _cross(y_c, z_d)
        x_norm = be.sqrt(_dot(x, x))
        x_d = tuple(c / x_norm for c in x)
        return x_d, _cross(z_d, x_d), z_d, f_norm

    def _torques(self, state, r, desired, f_norm, body, w_now, be):
        """U2, U3, U4 [N m]: the geometric attitude law with the flatness feedforward."""
        a = self.params.airframe
        x_d, y_d, z_d = desired
        _, jerk, snap = _taylor(r, self.dt_s)
        c = f_norm / a.mass_kg                       # specific thrust wanted, m/s^2
        c1 = _dot(z_d, jerk)
        h = tuple((j - c1 * z) / c for j, z in zip(jerk, z_d))
        p_d, q_d = -_dot(h, y_d), _dot(h, x_d)
        yaw, yaw1, yaw2 = r.yaw_rad, r.yaw_rate_radps, r.yaw_acc_radps2
        x_c, y_c = (math.cos(yaw), math.sin(yaw), 0.0), (-math.sin(yaw), math.cos(yaw), 0.0)
        yc_z, xc_x = _dot(y_c, z_d), _dot(x_c, x_d)
        n = 1.0 / be.sqrt(1.0 - yc_z * yc_z)
        r_d = (yaw1 * xc_x + q_d * yc_z) * n
        ay = (_dot(x_d, snap) - 2.0 * c1 * q_d) / c - p_d * r_d
        ax = -(_dot(y_d, snap) + 2.0 * c1 * p_d) / c + q_d * r_d
        az = (2.0 * yaw1 * r_d * _dot(x_c, y_d) - 2.0 * yaw1 * q_d * _dot(x_c, z_d) - p_d * q_d * _dot(y_c, y_d)
              - p_d * r_d * yc_z + ay * yc_z + yaw2 * xc_x) * n
        b1, b2, b3 = body
        omega_w = tuple(p_d * x + q_d * y + r_d * z for x, y, z in zip(x_d, y_d, z_d))
        alpha_w = tuple(ax * x + ay * y + az * z for x, y, z in zip(x_d, y_d, z_d))
        w_d = (_dot(b1, omega_w), _dot(b2, omega_w), _dot(b3, omega_w))
        al_d = (_dot(b1, alpha_w), _dot(b2, alpha_w), _dot(b3, alpha_w))
        # M_ij = d_i . b_j; e_R = vee(M - M^T) / 2
        e_r = (0.5 * (_dot(z_d, b2) - _dot(y_d, b3)),
               0.5 * (_dot(x_d, b3) - _dot(z_d, b1)),
               0.5 * (_dot(y_d, b1) - _dot(x_d, b2)))
        w = state.rates_radps_flu
        w_x_wd = _cross(w, w_d)
        kr, kw = self._kr, self._kw
        alpha = tuple(-kr * e_r[i] - kw * (w[i] - w_d[i]) - w_x_wd[i] + al_d[i] for i in range(3))
        ixx, iyy, izz, jr = a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2, a.rotor_inertia_kgm2
        wr = sum(s * wi for s, wi in zip(self._spin, w_now))
        p, q, rr = w
        return (ixx * alpha[0] - (iyy - izz) * q * rr + jr * q * wr,
                iyy * alpha[1] - (izz - ixx) * p * rr - jr * p * wr,
                izz * alpha[2] - (ixx - iyy) * p * q)

    def _rotor_targets(self, inputs, be):
        """Rotor speeds [rad/s] for the inputs (U1 [N], U2, U3, U4 [N m]): the inverse mixer."""
        return tuple(be.sqrt(be.maximum(sum(m * u for m, u in zip(row, inputs)), 0.0))
                     for row in self._inverse_mixer)


def _body_axes(q):
    """The columns of R(q), body FLU axes in ENU."""
    w, x, y, z = q
    return ((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)),
            (2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)),
            (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)))
