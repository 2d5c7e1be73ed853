"""What a value becomes on the MAVLink wire, shared by every path that must agree bit for bit.

HIL_ACTUATOR_CONTROLS carries normalised controls as float32; the SITL clamps each to [0, 1] and
drives the motor with V = Vmin + c (Vmax - Vmin), computed in float64 from the float32 value.
PARAM_SET carries float32 too: the SITL reads the value as the shortest decimal that rounds to
the same float32 (0.468f sets 0.468), so an INIT_* value reaches it rounded that way. The
offline paths (feedforward, Monte Carlo) apply the same round trips, so that they fly exactly the
numbers the SITL flies.
"""
from __future__ import annotations

import numpy as np

from vehicle import Airframe


def controls_from_volts(volts_v, airframe: Airframe) -> np.ndarray:
    """Normalised controls c = (V - Vmin) / (Vmax - Vmin), clipped to [0, 1], as float32."""
    span = airframe.vmax_v - airframe.vmin_v
    c = (np.asarray(volts_v, dtype=float) - airframe.vmin_v) / span
    return np.clip(c, 0.0, 1.0).astype(np.float32)


def volts_from_controls(controls, airframe: Airframe) -> np.ndarray:
    """The voltages the SITL applies for float32 controls: Vmin + c (Vmax - Vmin), float64, V."""
    c = np.clip(np.asarray(controls, dtype=np.float32).astype(float), 0.0, 1.0)
    return airframe.vmin_v + c * (airframe.vmax_v - airframe.vmin_v)


def wire_volts(volts_v, airframe: Airframe) -> np.ndarray:
    """Voltages after the round trip through float32 controls: what the vehicle really gets, V."""
    return volts_from_controls(controls_from_volts(volts_v, airframe), airframe)


def wire_float(values) -> tuple[float, ...]:
    """Each value as a PARAM_SET delivers it: the shortest decimal of its float32, read as float64."""
    return tuple(float(str(v)) for v in np.asarray(values, dtype=float).astype(np.float32))


def sitl_params(params) -> dict[str, float]:
    """The SITL's MAVLink parameters (issue 3's names) for a vehicle.Params, in SI units and rad."""
    a, w, i, ini = params.airframe, params.wind, params.integration, params.initial
    values = {
        "SIM_MASS": a.mass_kg, "SIM_IXX": a.ixx_kgm2, "SIM_IYY": a.iyy_kgm2, "SIM_IZZ": a.izz_kgm2,
        "SIM_ARM_L": a.arm_length_m, "SIM_KT": a.thrust_coeff_b, "SIM_KD": a.drag_coeff_d,
        "SIM_JR": a.rotor_inertia_kgm2, "SIM_MOT_AM2": a.motor_am2_per_rad, "SIM_MOT_BM": a.motor_bm_radps2_per_v,
        "SIM_VMIN": a.vmin_v, "SIM_VMAX": a.vmax_v, "SIM_WMAX": a.wmax_radps, "SIM_GRAVITY": a.gravity_mps2,
        "SIM_DT": i.dt_s, "SIM_H": i.h_s, "SIM_FRAME": float(a.frame == "x"),
        "SIM_ATT_EULER": float(i.attitude == "euler"), "SIM_GROUND": float(params.ground.enabled),
        "WIND_ENABLE": float(w.enabled), "WIND_SEED": float(w.seed), "WIND_SIGMA": w.sigma_n, "WIND_TAU": w.tau_s,
        "WIND_GUST_T0": w.gust_t0_s, "WIND_GUST_T1": w.gust_t1_s,
        "WIND_GUST_X": w.gust_x_n, "WIND_GUST_Y": w.gust_y_n, "WIND_GUST_Z": w.gust_z_n,
    }
    names = ("INIT_X", "INIT_Y", "INIT_Z", "INIT_VX", "INIT_VY", "INIT_VZ", "INIT_ROLL", "INIT_PITCH", "INIT_YAW",
             "INIT_P", "INIT_Q", "INIT_R", "INIT_W1", "INIT_W2", "INIT_W3", "INIT_W4")
    initial = (*ini.pos_enu_m, *ini.vel_enu_mps, *ini.euler_rad, *ini.rates_radps_flu, *ini.rotor_radps)
    values.update(zip(names, initial))
    return values


SCENARIO_SET = ("WIND_ENABLE", "WIND_SEED", "SIM_GROUND")
"""Besides INIT_*, the parameters a scenario sets; the others it only checks (see flight.fly_mavlink)."""
