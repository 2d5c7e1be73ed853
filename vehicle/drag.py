"""Drag from the air relative to the vehicle (docs/model.md section 14).

With v_rel = v_air - v (ENU, the air's velocity seen from the vehicle) and b = R^T v_rel its body
(FLU) components:

- body (parasitic) drag, quadratic, per-axis C_d A in FLU:
      F_body,j = 1/2 rho (C_d A)_j |v_rel| b_j           (j = x, y, z of FLU)
- rotor drag (the H-force of blade flapping and induced drag, Faessler et al. 2018, Kai et al.
  2017), linear in the in-plane relative velocity and proportional to the sum of rotor speeds:
      F_rotor = k_r (sum_i W_i) (b_x, b_y, 0)

Both push the vehicle along the relative air; their sum rotated back to ENU is
R diag(d_x, d_y, d_z) R^T v_rel with d_x,y = 1/2 rho (C_d A)_x,y |v_rel| + k_r sum W and
d_z = 1/2 rho (C_d A)_z |v_rel| [kg/s], which for a rotation R (R R^T = I) is

      F = d_x v_rel + (d_y - d_x) b_y c_2 + (d_z - d_x) b_z c_3,     c_j = R e_j (R's columns),

the form computed here (and in vehicle/extended.py): fewer operations, no x column. The template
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
        _, r12, r13, _, r22, r23, _, r32, r33 = rot
        rx, ry, rz = v_rel_enu
        speed = sqrt(rx * rx + ry * ry + rz * rz)
        dx = cx * speed + kr * w_sum
        ty = (cy - cx) * speed * (r12 * rx + r22 * ry + r32 * rz)
        tz = (cz * speed - dx) * (r13 * rx + r23 * ry + r33 * rz)
        return (dx * rx + ty * r12 + tz * r13, dx * ry + ty * r22 + tz * r23, dx * rz + ty * r32 + tz * r33)

    return force
