"""Ground contact with the plane z = 0 of ENU, at the centre of mass (docs/model.md section 9).

While the vehicle is below the plane (penetration pen = -z > 0):

    F_n = max(k pen - c v_z, 0)                              normal force, +z (ENU), N
    F_f = -min(c_slide, mu F_n / |v_h|) v_h                  friction, v_h = (v_x, v_y), N
    tau = -c_rot (p, q, r)                                   body-rate damping torque, N m, FLU

the friction viscous (c_slide per unit slip speed) below the slip speed mu F_n / c_slide and
Coulomb (mu F_n) above it, bounded by c_slide so that RK4 stays stable; nothing acts for z >= 0.
The template interface: `make_contact(params, be)` -> contact(z_m, vel_enu_mps, rates_radps_flu)
-> (force [N, ENU], torque [N m, FLU]). vehicle/extended.py emits the same expressions.
"""
from __future__ import annotations

from .params import Params


def make_contact(params: Params, be):
    g = params.ground
    k, c, mu, c_slide, c_rot = (g.stiffness_npm, g.damping_nspm, g.friction_mu, g.friction_viscous_nspm,
                                g.rot_damping_nms)
    maximum, minimum, sqrt = be.maximum, be.minimum, be.sqrt

    def contact(z_m, vel_enu_mps, rates_radps_flu):
        vx, vy, vz = vel_enu_mps
        p, q, r = rates_radps_flu
        pen = maximum(-z_m, 0.0)
        touching = pen > 0.0
        fn = maximum(k * pen - c * vz * touching, 0.0)
        fr = minimum(c_slide * touching, mu * fn / sqrt(vx * vx + vy * vy + 1e-12))
        damp = c_rot * touching
        return (-fr * vx, -fr * vy, fn), (-damp * p, -damp * q, -damp * r)

    return contact
