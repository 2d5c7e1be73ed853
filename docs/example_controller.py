"""A minimal closed-loop controller for `python -m gcs_scripts ... --controller docs/example_controller.py:Hover`
(docs/control.md section 2): a PD on the height and the attitude, the steady motor map for the voltages."""
from vehicle import hover_rotor_speed_radps
from vehicle.mixer import mixer_matrix, rotor_layout
import numpy as np


class Hover:
    def __init__(self, params):
        a = params.airframe
        self.a = a
        m = mixer_matrix(rotor_layout(a.frame, a.arm_length_m), a.thrust_coeff_b, a.drag_coeff_d)
        self.inverse = np.linalg.inv(m).tolist()
        self.w_h = hover_rotor_speed_radps(a)

    def reset(self):
        pass

    def update(self, t_s, state, reference):
        a = self.a
        ez = reference.pos_enu_m[2] - state.pos_enu_m[2]
        evz = reference.vel_enu_mps[2] - state.vel_enu_mps[2]
        u1 = a.mass_kg * (a.gravity_mps2 + reference.acc_enu_mps2[2] + 4.0 * ez + 4.0 * evz)
        w, x, y, z = state.quat_wxyz_enu_flu                  # small angles: roll ~ 2x, pitch ~ 2y
        p, q, r = state.rates_radps_flu
        torques = [-a.ixx_kgm2 * (100.0 * 2.0 * x + 20.0 * p),
                   -a.iyy_kgm2 * (100.0 * 2.0 * y + 20.0 * q),
                   -a.izz_kgm2 * (100.0 * 2.0 * z + 20.0 * r)]
        inputs = [u1] + torques
        w_sq = [sum(m * u for m, u in zip(row, inputs)) for row in self.inverse]
        return [a.motor_am2_per_rad * max(s, 0.0) / a.motor_bm_radps2_per_v for s in w_sq]
