"""Drag from the air relative to the vehicle (docs/model.md section 14).

With v_rel = v_air - v (ENU, the air's velocity seen from the vehicle) and b = R^T v_rel its body
(FLU) components:

- body (parasitic) drag, quadratic, per-axis C_d A in FLU:
      F_body,j = 1/2 rho (C_d A)_j |v_rel| b_j           (j = x, y, z of FLU)
- rotor drag (the H-force of blade flapping and induced drag, Faessler et al. 2018, Kai et al.
  2017), linear in the in-plane relative velocity and proportional to the sum of rotor speeds:
      F_rotor = k_r (sum_i W_i) (b_x, b_y, 0)

Both push the vehicle along the relative air; their sum is rotated back to ENU. The template
interface: `make_drag(params, be)` -> force(rot, v_rel_enu, w_sum) -> force ENU [N], `rot` the nine
entries of R (body FLU to world ENU), row by row.
"""
from __future__ import annotations

from .params import Params


def make_drag(params: Params, be):
    d = params.drag
    half_rho = 0.5 * params.air.density_kgpm3
    cx, cy, cz = half_rho * d.cda_x_m2, half_rho * d.cda_y_m2, half_rho * d.cda_z_m2
    kr = d.rotor_coeff
    sqrt = be.sqrt

    def force(rot, v_rel_enu, w_sum):
        r11, r12, r13, r21, r22, r23, r31, r32, r33 = rot
        rx, ry, rz = v_rel_enu
        bx = r11 * rx + r21 * ry + r31 * rz
        by = r12 * rx + r22 * ry + r32 * rz
        bz = r13 * rx + r23 * ry + r33 * rz
        speed = sqrt(rx * rx + ry * ry + rz * rz)
        k_rot = kr * w_sum
        fx = (cx * speed + k_rot) * bx
        fy = (cy * speed + k_rot) * by
        fz = cz * speed * bz
        return (r11 * fx + r12 * fy + r13 * fz, r21 * fx + r22 * fy + r23 * fz, r31 * fx + r32 * fy + r33 * fz)

    return force
