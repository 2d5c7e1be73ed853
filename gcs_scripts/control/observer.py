"""External-force (disturbance) observer: the force the model does not explain, N, world ENU.

From two consecutive states (t0, t0 + T) the force over the frame is measured as

    F = m (v1 - v0) / T + m g e3 - z_B,mid b sum_i (integral of W_i^2 dt) / T

with z_B,mid the body z axis at the frame's middle (from the normalised sum of the two
quaternions) and each rotor's impulse from the closed-form motor solution through the measured
speeds W0 -> W1 (gcs_scripts.control.motor: it needs Am2 but not Bm, so a wrong Bm costs nothing).
The estimate follows it with a first-order filter, F_hat += (1 - exp(-w_o T)) (F - F_hat). It is
held while the vehicle touches the ground (z <= 0 at either end), where the contact force is not
a disturbance to cancel. Wind, a wrong mass or thrust coefficient all show up in it. Its gain
rises linearly over the first SOFT_START_S of updates: a vehicle that starts in a wind it does not
know yet would otherwise be asked for a step of tilt its rotors cannot follow within a frame.
"""
from __future__ import annotations

import math

from vehicle import Params

from .motor import drive_for_speed, per_rotor, rotor_sum, squared_speed_impulse

SOFT_START_S = 0.2


class ForceObserver:
    def __init__(self, params: Params, bandwidth_radps: float):
        a = params.airframe
        self.mass_kg, self.g = a.mass_kg, a.gravity_mps2
        self.b, self.am2 = a.thrust_coeff_b, a.motor_am2_per_rad
        self.dt_s = params.integration.dt_s
        self.ground = params.ground.enabled
        self.gain = 1.0 - math.exp(-bandwidth_radps * self.dt_s)
        self.reset()

    def reset(self) -> None:
        self.force_enu_n = (0.0, 0.0, 0.0)
        self._updates = 0

    def measure(self, s0, s1):
        """The force over the frame from state s0 to s1 (one frame apart), N, ENU."""
        T, am2 = self.dt_s, self.am2
        drives = per_rotor(drive_for_speed, s0.rotor_radps, s1.rotor_radps, am2, T)
        total = rotor_sum(squared_speed_impulse, s0.rotor_radps, s1.rotor_radps, drives, am2, T)
        thrust = self.b * total / T
        (w0, x0, y0, z0), (w1, x1, y1, z1) = s0.quat_wxyz_enu_flu, s1.quat_wxyz_enu_flu
        w, x, y, z = w0 + w1, x0 + x1, y0 + y1, z0 + z1
        n2 = w * w + x * x + y * y + z * z
        m = self.mass_kg
        (u0, u1, u2), (v0, v1, v2) = s0.vel_enu_mps, s1.vel_enu_mps
        return (m * (v0 - u0) / T - 2.0 * (x * z + w * y) / n2 * thrust,
                m * (v1 - u1) / T - 2.0 * (y * z - w * x) / n2 * thrust,
                m * (v2 - u2) / T + m * self.g - (1.0 - 2.0 * (x * x + y * y) / n2) * thrust)

    def update(self, s0, s1):
        """Fold in the frame s0 -> s1; returns the estimate, N, ENU."""
        m0, m1, m2 = self.measure(s0, s1)
        self._updates += 1
        gain = self.gain * min(1.0, self._updates * self.dt_s / SOFT_START_S)
        if self.ground:
            gain = gain * ((s0.pos_enu_m[2] > 0.0) * (s1.pos_enu_m[2] > 0.0))
        f0, f1, f2 = self.force_enu_n
        self.force_enu_n = (f0 + gain * (m0 - f0), f1 + gain * (m1 - f1), f2 + gain * (m2 - f2))
        return self.force_enu_n
