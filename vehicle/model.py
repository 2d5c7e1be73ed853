"""The quadrotor's equations of motion (docs/model.md sections 2-4), written once over state components.

The state is a tuple laid out by `vehicle.state.state_layout` (world frame ENU, body frame FLU):
position [m], velocity [m/s], attitude (unit quaternion or the paper's Z-Y-X Euler angles [rad]),
body rates [rad/s] and one speed per rotor [rad/s]; the model reads and writes it by component
name. Each entry is a float (one vehicle) or an (N,) numpy array (N vehicles); the same code
serves both through a small `Backend` of the elementwise functions the equations need.

Inputs: the motor drive Bm V_i [rad/s^2] of each rotor (V_i the voltage, already clamped to
[Vmin, Vmax]; `motor_drive` computes it once per frame) and the wind force F_w [N], ENU, which the
air applies to the vehicle.

The models beyond the paper (docs/model.md sections 13-16: air velocity and drag, battery, ground
effect) are chosen when the derivative is built: with all of them off `make_derivative` returns
the paper's derivative, unchanged; with any on, an extended one whose inputs are the duty cycles
c_i (battery on) or the drives, and the air's velocity [m/s, ENU] (`air.model` "air") or the force.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .mixer import mixer_matrix, rotor_layout
from .params import Params
from .state import state_layout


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


def extensions(params: Params) -> tuple[bool, bool, bool, bool]:
    """(air velocity, drag, battery, ground effect): which models beyond the paper's are on."""
    return (params.air.model == "air", params.drag.enabled, params.battery.enabled, params.ground_effect.enabled)


def quat_rotation(att, be):
    """R (body FLU to world ENU) of a unit quaternion, its nine entries row by row."""
    w, x, y, z = att
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


def _euler_rotation(att, be):
    """R = Rz(psi) Ry(theta) Rx(phi), its nine entries row by row."""
    phi, theta, psi = att
    cph, sph = be.cos(phi), be.sin(phi)
    cth, sth = be.cos(theta), be.sin(theta)
    cps, sps = be.cos(psi), be.sin(psi)
    return (cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph,
            sps * cth, sps * sth * sph + cps * cph, sps * sth * cph - cps * sph,
            -sth, cth * sph, cth * cph)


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
    """Bm V_i [rad/s^2] for the clamped voltages: the input term of dW_i/dt = -Am2 W_i^2 + Bm V_i."""
    bm = params.airframe.motor_bm_radps2_per_v
    return tuple(bm * v for v in volts_v)


def _rotor_functions(params: Params, be: Backend):
    """terms(w, drive) -> (U1 [N], U2, U3, U4 [N m], Wr [rad/s], (dW_i/dt [rad/s^2], ...)) and
    clamp(w) -> each W_i kept in [0, Wmax], for the rotor speeds w and the drives Bm V_i. Generated
    unrolled for the airframe's rotors, the torques (rows 2-4 of the mixer matrix) without their
    zero terms (the plus frame has two per row: a third of the batch cost of the mixer)."""
    a = params.airframe
    rotors = rotor_layout(a.frame, a.arm_length_m)
    mix = mixer_matrix(rotors, a.thrust_coeff_b, a.drag_coeff_d).tolist()
    n = range(len(rotors))

    def each(template):
        return ", ".join(template.format(i=i) for i in n) + ","

    u1 = f"{a.thrust_coeff_b!r} * ({' + '.join(f'sq{i}' for i in n)})"
    u234 = [" + ".join(f"{c!r} * sq{i}" for i, c in enumerate(row) if c != 0.0) or "0.0 * sq0" for row in mix[1:]]
    wr = " ".join(f"{'+' if r.spin > 0 else '-'} w{i}" for i, r in zip(n, rotors)).removeprefix("+ ")
    rates = each(f"d{{i}} - {a.motor_am2_per_rad!r} * sq{{i}}")
    src = "\n".join([
        "def terms(w, drive):",
        f"    {each('w{i}')} = w",
        f"    {each('d{i}')} = drive",
        f"    {each('sq{i}')} = {each('w{i} * w{i}')}",
        f"    return ({u1}, {', '.join(u234)}, {wr}, ({rates}))",
        "def clamp(w):",
        f"    {each('w{i}')} = w",
        f"    return ({each(f'hi(lo(w{{i}}, 0.0), {a.wmax_radps!r})')})\n"])
    ns: dict = {"lo": be.maximum, "hi": be.minimum}
    exec(src, ns)  # generated from the templates above only
    return ns["terms"], ns["clamp"]


def _battery_functions(params: Params, be: Backend):
    """sums(w) -> (sum_i W_i, sum_i W_i^3) and drives(duty, v_term) -> each Bm clamp(c_i V_term,
    Vmin, Vmax), generated unrolled for the airframe's rotors."""
    a = params.airframe
    n = range(a.rotor_count)

    def each(template):
        return ", ".join(template.format(i=i) for i in n) + ","
    src = "\n".join([
        "def sums(w):",
        f"    {each('w{i}')} = w",
        f"    return ({' + '.join(f'w{i}' for i in n)}, {' + '.join(f'w{i} * w{i} * w{i}' for i in n)})",
        "def drives(duty, vt):",
        f"    {each('c{i}')} = duty",
        f"    return ({each(f'{a.motor_bm_radps2_per_v!r} * hi(lo(c{{i}} * vt, {a.vmin_v!r}), {a.vmax_v!r})')})\n"])
    ns: dict = {"lo": be.maximum, "hi": be.minimum}
    exec(src, ns)  # generated from the templates above only
    return ns["sums"], ns["drives"]


def make_derivative(params: Params, be: Backend = FLOAT):
    """f(state, drive, force_enu) -> d(state)/dt for the airframe, ground and attitude form of params.

    With a model beyond the paper's on (`extensions`), f(state, command, ext): command the duty
    cycles c_i (battery on) or the drives Bm V_i, ext the air's velocity [m/s, ENU] (air model) or
    the wind force [N, ENU]."""
    if any(extensions(params)):
        from .extended import build
        return build(params, be is FLOAT)[0]
    a, g = params.airframe, params.ground
    layout = state_layout(params)
    rotor_terms, _ = _rotor_functions(params, be)
    inv_m, grav = 1.0 / a.mass_kg, a.gravity_mps2
    ixx, iyy, izz, jr = a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2, a.rotor_inertia_kgm2
    i_yz, i_zx, i_xy = (iyy - izz) / ixx, (izz - ixx) / iyy, (ixx - iyy) / izz
    kinematics = _quat_kinematics if layout.attitude == "quaternion" else _euler_kinematics
    ground = g.enabled
    k_g, c_g, mu, c_slide, c_rot = (g.stiffness_npm, g.damping_nspm, g.friction_mu,
                                    g.friction_viscous_nspm, g.rot_damping_nms)
    maximum, minimum, sqrt = be.maximum, be.minimum, be.sqrt
    sl = layout.slices
    i_z = sl["pos_enu_m"].start + 2  # of the position, only the height enters (ground contact)
    vel, att, rates, rotors = sl["vel_enu_mps"], sl["attitude"], sl["rates_radps_flu"], sl["rotor_radps"]
    pack = layout.pack

    def derivative(s, drive, force_enu):
        z = s[i_z]
        v = s[vel]
        vx, vy, vz = v
        p, q, r = s[rates]
        fx, fy, fz = force_enu
        u1, u2, u3, u4, wr, rotor_rate = rotor_terms(s[rotors], drive)
        (c13, c23, c33), att_rate = kinematics(s[att], p, q, r, be)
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
        return pack(pos_enu_m=v,
                    vel_enu_mps=((c13 * u1 + fx) * inv_m, (c23 * u1 + fy) * inv_m, (c33 * u1 + fz) * inv_m - grav),
                    attitude=att_rate,
                    rates_radps_flu=(i_yz * q * r + (u2 - jr * q * wr) / ixx,
                                     i_zx * p * r + (u3 + jr * p * wr) / iyy,
                                     i_xy * p * q + u4 / izz),
                    rotor_radps=rotor_rate)

    return derivative


def make_reference_derivative(params: Params, be: Backend = FLOAT):
    """The paper's derivative with the chosen models beyond it, written plainly over the models'
    modules; each branch below is on a constant of the build. The reference of the generated
    derivative and stepper that the simulation runs (vehicle/extended.py: equal to float rounding)."""
    from . import battery as battery_model
    from .drag import make_drag
    from .ground_effect import make_gain

    a, g = params.airframe, params.ground
    air_model, drag_on, battery_on, ge_on = extensions(params)
    layout = state_layout(params)
    rotor_terms, _ = _rotor_functions(params, be)
    inv_m, grav = 1.0 / a.mass_kg, a.gravity_mps2
    ixx, iyy, izz, jr = a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2, a.rotor_inertia_kgm2
    i_yz, i_zx, i_xy = (iyy - izz) / ixx, (izz - ixx) / iyy, (ixx - iyy) / izz
    quat = layout.attitude == "quaternion"
    kinematics = _quat_kinematics if quat else _euler_kinematics
    rotation = quat_rotation if quat else _euler_rotation
    ground = g.enabled
    k_g, c_g, mu, c_slide, c_rot = (g.stiffness_npm, g.damping_nspm, g.friction_mu,
                                    g.friction_viscous_nspm, g.rot_damping_nms)
    maximum, minimum, sqrt = be.maximum, be.minimum, be.sqrt
    sl = layout.slices
    i_z = sl["pos_enu_m"].start + 2
    vel, att, rates, rotors = sl["vel_enu_mps"], sl["attitude"], sl["rotor_radps"], sl["rotor_radps"]
    rates = sl["rates_radps_flu"]
    pack = layout.pack
    drag = make_drag(params, be) if drag_on else None
    gain = make_gain(params, be) if ge_on else None
    sums, drives = _battery_functions(params, be)
    if battery_on:
        bat = params.battery
        i_soc = sl["battery_soc"].start
        ocv = battery_model.make_ocv(bat, be is not FLOAT)
        current = battery_model.make_current(bat, be)
        r_int, inv_eta, d_coeff = bat.r_int_ohm, 1.0 / bat.efficiency, a.drag_coeff_d
        soc_per_a = battery_model.soc_rate_per_a(bat)

    def derivative(s, command, ext):
        z = s[i_z]
        v = s[vel]
        vx, vy, vz = v
        p, q, r = s[rates]
        w = s[rotors]
        if battery_on or drag_on:
            w_sum, w_cubes = sums(w)
        if battery_on:
            ocv_v = ocv(s[i_soc])
            current_a = current(ocv_v, d_coeff * w_cubes * inv_eta)
            drive = drives(command, ocv_v - current_a * r_int)
        else:
            drive = command
        u1, u2, u3, u4, wr, rotor_rate = rotor_terms(w, drive)
        if ge_on:
            k = gain(z)
            u1, u2, u3 = u1 * k, u2 * k, u3 * k
        (c13, c23, c33), att_rate = kinematics(s[att], p, q, r, be)
        if air_model:
            fx = fy = fz = 0.0
            ax, ay, az = ext
        else:
            fx, fy, fz = ext
            ax = ay = az = 0.0
        if drag_on:
            dx, dy, dz = drag(rotation(s[att], be), (ax - vx, ay - vy, az - vz), w_sum)
            fx, fy, fz = fx + dx, fy + dy, fz + dz
        if ground:
            pen = maximum(-z, 0.0)
            touching = pen > 0.0
            fn = maximum(k_g * pen - c_g * vz * touching, 0.0)
            fr = minimum(c_slide * touching, mu * fn / sqrt(vx * vx + vy * vy + 1e-12))
            fx = fx - fr * vx
            fy = fy - fr * vy
            fz = fz + fn
            damp = c_rot * touching
            u2 = u2 - damp * p
            u3 = u3 - damp * q
            u4 = u4 - damp * r
        extra = {"battery_soc": (soc_per_a * current_a,)} if battery_on else {}
        return pack(pos_enu_m=v,
                    vel_enu_mps=((c13 * u1 + fx) * inv_m, (c23 * u1 + fy) * inv_m, (c33 * u1 + fz) * inv_m - grav),
                    attitude=att_rate,
                    rates_radps_flu=(i_yz * q * r + (u2 - jr * q * wr) / ixx,
                                     i_zx * p * r + (u3 + jr * p * wr) / iyy,
                                     i_xy * p * q + u4 / izz),
                    rotor_radps=rotor_rate, **extra)

    return derivative


def make_battery_status(params: Params, be: Backend = FLOAT):
    """status(state) -> (terminal voltage [V], current [A], state of charge) of a state with the
    battery on: the same expressions the derivative uses, at that state (generated unrolled,
    vehicle/extended.py)."""
    from .extended import build
    return build(params, be is FLOAT)[2]


def make_reference_battery_status(params: Params, be: Backend = FLOAT):
    """make_battery_status written plainly over vehicle/battery.py (the generated one's reference)."""
    from . import battery as battery_model
    layout = state_layout(params)
    bat, a = params.battery, params.airframe
    sums, _ = _battery_functions(params, be)
    ocv = battery_model.make_ocv(bat, be is not FLOAT)
    current = battery_model.make_current(bat, be)
    i_soc, rotors = layout.slices["battery_soc"].start, layout.slices["rotor_radps"]
    r_int, inv_eta, d_coeff = bat.r_int_ohm, 1.0 / bat.efficiency, a.drag_coeff_d

    def status(s):
        soc = s[i_soc]
        ocv_v = ocv(soc)
        current_a = current(ocv_v, d_coeff * sums(s[rotors])[1] * inv_eta)
        return ocv_v - current_a * r_int, current_a, soc

    return status


def make_constraint(params: Params, be: Backend = FLOAT):
    """constrain(state) -> the state kept admissible after a step: each rotor speed in [0, Wmax] and,
    in the quaternion form, the attitude renormalised to a unit quaternion."""
    layout = state_layout(params)
    _, clamp = _rotor_functions(params, be)
    att, rotors = layout.slices["attitude"], layout.slices["rotor_radps"]
    sqrt = be.sqrt
    if layout.attitude == "euler":
        replace = layout.replacer("rotor_radps")
        return lambda s: replace(s, clamp(s[rotors]))
    replace = layout.replacer("attitude", "rotor_radps")

    def constrain(s):
        qw, qx, qy, qz = s[att]
        norm = sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        return replace(s, (qw / norm, qx / norm, qy / norm, qz / norm), clamp(s[rotors]))

    return constrain
