"""PX4 parameters for this vehicle, derived from its own numbers (vehicle.Params, X frame).

Motor command c in [0, 1] is the voltage V = Vmin + c (Vmax - Vmin). At steady state the motor
model dW/dt = -Am2 W^2 + Bm V gives W^2 = Bm V / Am2: thrust b W^2 is linear in V, hence in c
(THR_MDL_FAC = 0, PX4's linear thrust model), until W reaches Wmax.

- MPC_THR_HOVER: the command of the hover voltage V_h (0.127).
- MPC_THR_MAX: 0.9 of the command at which the rotors saturate at Wmax (0.559), so that even full
  collective thrust leaves a margin for attitude torque; MPC_THR_MIN: 0.4 of hover (descent with
  up to 0.6 g), which is below hover as it must be and above PX4's lowest allowed 0.05.
- Yaw: PX4's rate controller commands a normalised torque; its allocator turns it into motor
  commands through the pseudo-inverse of the rotor effectiveness, normalised as PX4's
  ControlAllocationPseudoInverse does. Through our mixer and inertia a unit yaw command is an
  angular acceleration K (157 rad/s^2), delayed by the motor lag tau = 1/(2 Am2 W_h) (0.161 s).
  The rate loop K kp / (s (tau s + 1)) has damping 1 / (2 sqrt(K kp tau)); kp is chosen for a
  damping of 0.7 (the stock 0.2 gives 0.22, a limit cycle), the integral corner and the yaw angle
  loop a factor 4 below the rate loop's natural frequency 1 / (2 zeta tau) (4.4 rad/s).
- Roll and pitch keep PX4's defaults: with their derivative term the same model gives a natural
  frequency of 28 rad/s and a damping of 0.39, with the angle loop (MC_ROLL_P 4) well inside; see
  `roll_pitch_check`.
- CA_ROTOR*: positions (FRD, m) from the vehicle's X layout, KM = d/b (positive for the
  counter-clockwise rotors 0 and 1), CT the thrust at command 1 of the linear model (N).
- NAV_MC_ALT_RAD: the vertical acceptance of mission items, 0.1 m instead of 0.8 m. The paper's
  paths are a few metres long at 1 m above the ground: with 0.8 m PX4 counts a 1 m take-off
  reached at 0.2 m and starts the path from there.
"""
from __future__ import annotations

import math

import numpy as np

from vehicle import Params, frames
from vehicle.mixer import mixer_matrix, rotor_layout
from vehicle.params import Airframe

from ..common.autopilot_vehicle import hover_command, motor_time_constant_s, saturation_command, thrust_at_full_command_n

RATE_LOOP_DAMPING = 0.7
LOOP_SEPARATION = 4.0
"""Integral corner and attitude loop bandwidth sit this factor below the rate loop's frequency."""
THR_MAX_OF_SATURATION = 0.9
THR_MIN_OF_HOVER = 0.4
PX4_DEFAULT_ROLLRATE_P = 0.15
PX4_DEFAULT_ROLLRATE_D = 0.003
MISSION_ALT_ACCEPTANCE_M = 0.1


def rotor_geometry(a: Airframe) -> list[tuple[float, float, float]]:
    """(px_m, py_m, km) of each PX4 rotor 0..3: position FRD, KM = d/b signed by spin (CCW +)."""
    km = a.drag_coeff_d / a.thrust_coeff_b
    out = []
    for r in rotor_layout("x", a.arm_length_m):
        px, py, _ = frames.flu_to_frd((r.x_m, r.y_m, 0.0))
        out.append((px, py, km * r.spin))
    return out


def px4_allocation(a: Airframe) -> np.ndarray:
    """PX4's normalised allocation matrix (4 motors x roll, pitch, yaw torque, thrust x, y, z):
    the pseudo-inverse of the rotor effectiveness, scaled as ControlAllocationPseudoInverse does."""
    ct = thrust_at_full_command_n(a)
    axis = np.array([0.0, 0.0, -1.0])
    cols = []
    for px, py, km in rotor_geometry(a):
        moment = ct * np.cross([px, py, 0.0], axis) - ct * km * axis
        cols.append(np.concatenate([moment, ct * axis]))
    mix = np.linalg.pinv(np.array(cols).T)
    n_roll, n_pitch = (np.count_nonzero(np.abs(mix[:, i]) > 1e-3) for i in (0, 1))
    rp_scale = max(math.sqrt(mix[:, 0] @ mix[:, 0] / (n_roll / 2)), math.sqrt(mix[:, 1] @ mix[:, 1] / (n_pitch / 2)))
    scale = [rp_scale, rp_scale, mix[:, 2].max()]
    for i in (3, 4, 5):
        nz = np.abs(mix[:, i]) > np.finfo(np.float32).eps
        scale.append(np.abs(mix[nz, i]).mean() if nz.any() else 1.0)
    return mix / np.array(scale)


def angular_accel_per_command(a: Airframe) -> tuple[float, float, float]:
    """Roll, pitch, yaw angular acceleration (rad/s^2, FRD) of a unit normalised torque command
    about each axis, through PX4's allocation, our steady-state motors, mixer and inertia."""
    mix = px4_allocation(a)
    w2_per_command = a.motor_bm_radps2_per_v * (a.vmax_v - a.vmin_v) / a.motor_am2_per_rad
    m = mixer_matrix(rotor_layout("x", a.arm_length_m), a.thrust_coeff_b, a.drag_coeff_d)
    inertia = (a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2)
    out = []
    for axis in range(3):
        torque_frd = frames.flu_to_frd(m[1:4] @ (mix[:, axis] * w2_per_command))
        out.append(float(torque_frd[axis] / inertia[axis]))
    return tuple(out)


def yaw_gains(a: Airframe) -> dict[str, float]:
    """MC_YAWRATE_P/I and MC_YAW_P from the yaw authority K and the motor lag tau."""
    k = angular_accel_per_command(a)[2]
    tau = motor_time_constant_s(a)
    kp = 1.0 / (4.0 * RATE_LOOP_DAMPING ** 2 * tau * k)
    wn = 1.0 / (2.0 * RATE_LOOP_DAMPING * tau)
    return {"MC_YAWRATE_P": kp, "MC_YAWRATE_I": kp * wn / LOOP_SEPARATION, "MC_YAW_P": wn / LOOP_SEPARATION}


def roll_pitch_check(a: Airframe) -> tuple[float, float]:
    """(natural frequency rad/s, damping) of the roll rate loop with PX4's default P and D:
    tau s^2 + (1 + K kd) s + K kp = 0."""
    k = angular_accel_per_command(a)[0]
    tau = motor_time_constant_s(a)
    wn = math.sqrt(k * PX4_DEFAULT_ROLLRATE_P / tau)
    return wn, (1.0 + k * PX4_DEFAULT_ROLLRATE_D) / (2.0 * tau * wn)


def px4_params(p: Params) -> dict[str, float | int]:
    """Name -> value of every parameter the shipped file sets; ints are PX4 INT32 parameters."""
    a = p.airframe
    values: dict[str, float | int] = {"CA_AIRFRAME": 0, "CA_ROTOR_COUNT": 4}
    ct = thrust_at_full_command_n(a)
    for i, (px, py, km) in enumerate(rotor_geometry(a)):
        values.update({f"CA_ROTOR{i}_PX": px, f"CA_ROTOR{i}_PY": py, f"CA_ROTOR{i}_KM": km, f"CA_ROTOR{i}_CT": ct})
    hover = hover_command(a)
    values.update({"THR_MDL_FAC": 0.0,
                   "MPC_THR_HOVER": hover,
                   "MPC_THR_MIN": THR_MIN_OF_HOVER * hover,
                   "MPC_THR_MAX": THR_MAX_OF_SATURATION * saturation_command(a)})
    values.update(yaw_gains(a))
    values["NAV_MC_ALT_RAD"] = MISSION_ALT_ACCEPTANCE_M
    return values
