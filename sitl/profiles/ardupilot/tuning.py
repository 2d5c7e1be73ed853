"""ArduCopter parameters for this vehicle, derived from its own numbers (vehicle.Params).

Thrust (sitl/profiles/common/autopilot_vehicle.py): steady-state thrust is linear in the motor command c, so
MOT_THST_EXPO 0. ArduPilot maps its thrust demand t in [0, 1] to c = SPIN_MIN + (SPIN_MAX -
SPIN_MIN) t, and PWM = 1000 + 1000 c (motors.py):
- MOT_SPIN_MAX: the command at which the rotors reach Wmax (0.559): no thrust beyond it;
- MOT_SPIN_MIN: 0.2 of the hover command (0.0255), the lowest thrust in flight 0.2 of hover
  (descents at up to 0.8 g), small so that thrust stays nearly proportional to t;
  MOT_SPIN_ARM: half of it (armed on the ground, the rotors idle at 0.1 of hover thrust);
- MOT_THST_HOVER: the hover command c_h = 0.127 (of the full PWM range) in ArduPilot's units,
  (c_h - SPIN_MIN) / (SPIN_MAX - SPIN_MIN) = 0.191; MOT_HOVER_LEARN 0 keeps it fixed.
Rate loops: ArduPilot's rate controller outputs a normalised torque u; its mixer moves each
motor's t by +-u/2 (roll, pitch and yaw factors normalised to 0.5). Through dF/dt, the arm (X:
l / sqrt 2 per axis; plus: l on two rotors), d/b and the inertia that is an angular acceleration
K u (X: roll and pitch 315, yaw 41.8 rad/s^2), delayed by the motor lag tau = 1 / (2 Am2 W_h) =
0.161 s. The loop K (kp + kd s) / (s (tau s + 1)) has tau s^2 + (1 + K kd) s + K kp = 0:
- roll and pitch: ArduPilot's default P 0.135 kept (natural frequency sqrt(K kp / tau) = 16.2
  rad/s), D for a damping of 0.7 (0.0085; the default 0.0036 gives 0.41), I = P as ArduPilot's default;
  the angle loop ATC_ANG_*_P 4x below the rate loop's frequency;
- yaw (P only): kp for a damping of 0.7 (the stock 0.3 of copter.parm gives 0.35: the +-27 deg
  limit cycle), the integral corner and ATC_ANG_YAW_P 4x below the loop's 1 / (2 zeta tau).
Vertical: PSC_ACCZ_P = MOT_THST_HOVER and PSC_ACCZ_I = 2 MOT_THST_HOVER (ArduPilot's rule).
Battery: the motors see an ideal supply of Vmax (the battery model, when on, is not seen by
ArduPilot's JSON interface), so SIM_BATT_VOLTAGE = Vmax, no voltage compensation
(MOT_BAT_VOLT_MAX/MIN 0) and cells x 3.5 V / 3.3 V as low / critical levels.
"""
from __future__ import annotations

import math

from vehicle import Params
from vehicle.mixer import rotor_layout
from vehicle.params import Airframe

from ..common.autopilot_vehicle import hover_command, motor_time_constant_s, saturation_command, thrust_at_full_command_n
from .motors import FRAME_TYPE, PWM_MAX_US, PWM_MIN_US

SPIN_MIN_OF_HOVER = 0.2
SPIN_ARM_OF_SPIN_MIN = 0.5
RATE_LOOP_DAMPING = 0.7
LOOP_SEPARATION = 4.0
ARDUPILOT_RATE_RP_P = 0.135
MIXER_FACTOR = 0.5
"""ArduPilot normalises the roll, pitch and yaw factors of its matrix mixer to a largest of 0.5."""
CELL_LOW_V, CELL_CRITICAL_V = 3.5, 3.3


def spin_limits(a: Airframe) -> tuple[float, float, float]:
    """(MOT_SPIN_ARM, MOT_SPIN_MIN, MOT_SPIN_MAX), fractions of the PWM range."""
    spin_min = SPIN_MIN_OF_HOVER * hover_command(a)
    return SPIN_ARM_OF_SPIN_MIN * spin_min, spin_min, saturation_command(a)


def thrust_hover(a: Airframe) -> float:
    """MOT_THST_HOVER: the hover command in ArduPilot's thrust units."""
    _, lo, hi = spin_limits(a)
    return (hover_command(a) - lo) / (hi - lo)


def angular_accel_per_command(a: Airframe, frame: str) -> tuple[float, float, float]:
    """Roll, pitch, yaw angular acceleration (rad/s^2) of a unit normalised torque u of
    ArduPilot's rate controller, through its mixer, our steady-state motors and inertia."""
    _, lo, hi = spin_limits(a)
    df_dt = thrust_at_full_command_n(a) * (hi - lo)
    rotors = rotor_layout(frame, a.arm_length_m)
    roll = sum(abs(r.y_m) for r in rotors if r.y_m) / max(abs(r.y_m) for r in rotors)
    pitch = sum(abs(r.x_m) for r in rotors if r.x_m) / max(abs(r.x_m) for r in rotors)
    arm_roll = max(abs(r.y_m) for r in rotors)
    arm_pitch = max(abs(r.x_m) for r in rotors)
    km = a.drag_coeff_d / a.thrust_coeff_b
    k = MIXER_FACTOR * df_dt
    return (k * roll * arm_roll / a.ixx_kgm2, k * pitch * arm_pitch / a.iyy_kgm2, k * len(rotors) * km / a.izz_kgm2)


def rate_gains(k: float, tau: float, kp: float | None) -> tuple[float, float, float]:
    """(kp, kd, natural frequency rad/s) of the rate loop with damping RATE_LOOP_DAMPING; kp None:
    P only, kp chosen for the damping."""
    z = RATE_LOOP_DAMPING
    if kp is None:
        kp = 1.0 / (4.0 * z * z * tau * k)
        return kp, 0.0, 1.0 / (2.0 * z * tau)
    wn = math.sqrt(k * kp / tau)
    return kp, max(0.0, (2.0 * z * wn * tau - 1.0) / k), wn


def ardupilot_params(p: Params, frame: str = "x") -> dict[str, float | int]:
    """Name -> value of every parameter of the shipped file."""
    a = p.airframe
    tau = motor_time_constant_s(a)
    k_roll, k_pitch, k_yaw = angular_accel_per_command(a, frame)
    arm, spin_min, spin_max = spin_limits(a)
    hover = thrust_hover(a)
    cells = p.battery.cells
    values: dict[str, float | int] = {
        "FRAME_CLASS": 1, "FRAME_TYPE": FRAME_TYPE[frame],
        "MOT_PWM_TYPE": 0, "MOT_PWM_MIN": PWM_MIN_US, "MOT_PWM_MAX": PWM_MAX_US,
        "MOT_THST_EXPO": 0.0, "MOT_SPIN_ARM": arm, "MOT_SPIN_MIN": spin_min, "MOT_SPIN_MAX": spin_max,
        "MOT_THST_HOVER": hover, "MOT_HOVER_LEARN": 0,
        "MOT_BAT_VOLT_MAX": 0.0, "MOT_BAT_VOLT_MIN": 0.0,
        "SIM_BATT_VOLTAGE": a.vmax_v, "BATT_CAPACITY": p.battery.capacity_mah,
        "BATT_LOW_VOLT": cells * CELL_LOW_V, "BATT_CRT_VOLT": cells * CELL_CRITICAL_V,
        "PSC_ACCZ_P": hover, "PSC_ACCZ_I": 2.0 * hover,
    }
    for axis, k in (("RLL", k_roll), ("PIT", k_pitch)):
        kp, kd, wn = rate_gains(k, tau, ARDUPILOT_RATE_RP_P)
        values.update({f"ATC_RAT_{axis}_P": kp, f"ATC_RAT_{axis}_I": kp, f"ATC_RAT_{axis}_D": kd,
                       f"ATC_ANG_{axis}_P": wn / LOOP_SEPARATION})
    kp, _, wn = rate_gains(k_yaw, tau, None)
    values.update({"ATC_RAT_YAW_P": kp, "ATC_RAT_YAW_I": kp * wn / LOOP_SEPARATION, "ATC_RAT_YAW_D": 0.0,
                   "ATC_ANG_YAW_P": wn / LOOP_SEPARATION})
    return values
