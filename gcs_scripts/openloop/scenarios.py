"""The paper's experiments as schedules: natural responses from hover and open-loop reference flights.

- thrust: from hover at 1 m, all four voltages step up 10 % at 0.5 s (3 s);
- roll, pitch, yaw: from hover, a torque pulse of 0.2 s about x_B, y_B or z_B at 0.5 s, made from
  the inverse mixer and the steady motor map V = Am2 W^2 / Bm (2 s);
- line, circle: docs/model.md section 8's references, flown with the flatness feedforward, in free air
  as the paper's model has it: the ground contact is switched off (SIM_GROUND 0), because with the
  wind about a quarter of the open-loop flights sink below z = 0 before the end, where the ground
  would end the comparison in a landing.

Each natural-response scenario has a verdict: a sentence that checks the flown history against
what the model predicts (signs from docs/model.md section 1, magnitudes from its equations).
"""
from __future__ import annotations

import math

import numpy as np

from vehicle import Params, hover_rotor_speed_radps
from vehicle.mixer import mixer_matrix, rotor_layout, rotor_speeds_sq_from_inputs

from .feedforward import feedforward
from ..flight import History
from ..references import Circle, Line
from .schedule import Schedule
from wire.controls import controls_from_volts, volts_from_controls
from wire.params import as_param_set

HOVER_ALTITUDE_M = 1.0
STEP_START_S = 0.5
THRUST_STEP = 0.10
"""Relative voltage step of the thrust scenario."""
PULSE_S = 0.2
PULSE_TORQUE_NM = {"roll": 1e-3, "pitch": 1e-3, "yaw": 5e-4}
_AXIS = {"roll": 0, "pitch": 1, "yaw": 2}

REFERENCES = {"line": Line(), "circle": Circle()}
NATURAL = ("thrust", "roll", "pitch", "yaw")
SCENARIOS = NATURAL + tuple(REFERENCES)
DESCRIPTIONS = {
    "thrust": "all voltages up a tenth from hover at 0.5 s (3 s): the altitude response",
    "roll": "a roll torque pulse from hover (2 s)",
    "pitch": "a pitch torque pulse from hover (2 s)",
    "yaw": "a yaw torque pulse from hover (2 s)",
    "line": "(0,0,1) -> (3,0,1.4) m, 7th-order smoothstep, 14 s, flatness feedforward",
    "circle": "r 0.8 m at 1.2 m, period 16 s, flatness feedforward",
}


def build(name: str, params: Params | None = None, wind: bool = False, seed: int = 0) -> Schedule:
    """The plan of scenario `name` (one of SCENARIOS) on `params` (the paper's by default)."""
    params = (params or Params()).replace("wind", enabled=wind, seed=seed)
    if name in REFERENCES:
        return reference_plan(name, REFERENCES[name], params)
    if name == "thrust":
        return _thrust_step(params)
    if name in _AXIS:
        return _torque_pulse(name, params)
    raise ValueError(f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})")


def reference_plan(name: str, reference, params: Params) -> Schedule:
    """The open-loop plan flying `reference` (a gcs_scripts.references object with duration_s) with
    the flatness feedforward on `params`, ground off, started on the reference."""
    params = params.replace("ground", enabled=False)
    n = round(reference.duration_s / params.integration.dt_s)
    ff = feedforward(reference, params, n)
    return Schedule(name, ff.params, ff.controls, ff.reference_enu_m, ff.clamped_frames)


def _hover(params: Params) -> Params:
    w_h = hover_rotor_speed_radps(params.airframe)
    return params.replace("initial", pos_enu_m=(0.0, 0.0, HOVER_ALTITUDE_M), vel_enu_mps=(0.0, 0.0, 0.0),
                          euler_rad=(0.0, 0.0, 0.0), rates_radps_flu=(0.0, 0.0, 0.0),
                          rotor_radps=as_param_set((w_h,) * params.airframe.rotor_count))


def _steady_controls(params: Params, inputs) -> np.ndarray:
    """Controls whose steady rotor speeds give inputs (U1 [N], U2, U3, U4 [N m])."""
    a = params.airframe
    w_sq = rotor_speeds_sq_from_inputs(rotor_layout(a.frame, a.arm_length_m), a.thrust_coeff_b, a.drag_coeff_d,
                                       inputs)
    return controls_from_volts(a.motor_am2_per_rad * w_sq / a.motor_bm_radps2_per_v, a)


def _frames(params: Params, t_s: float) -> int:
    return round(t_s / params.integration.dt_s)


def _thrust_step(params: Params) -> Schedule:
    p = _hover(params)
    a = p.airframe
    hover = _steady_controls(p, (a.mass_kg * a.gravity_mps2, 0.0, 0.0, 0.0))
    stepped = controls_from_volts(volts_from_controls(hover, a) * (1.0 + THRUST_STEP), a)
    n, k0 = _frames(p, 3.0), _frames(p, STEP_START_S)
    controls = np.array([hover if k < k0 else stepped for k in range(n)])
    return Schedule("thrust", p, controls)


def _torque_pulse(name: str, params: Params) -> Schedule:
    p = _hover(params)
    a = p.airframe
    weight = a.mass_kg * a.gravity_mps2
    pulse_inputs = [weight, 0.0, 0.0, 0.0]
    pulse_inputs[1 + _AXIS[name]] = PULSE_TORQUE_NM[name]
    hover, pulse = _steady_controls(p, (weight, 0.0, 0.0, 0.0)), _steady_controls(p, pulse_inputs)
    n, k0, k1 = _frames(p, 2.0), _frames(p, STEP_START_S), _frames(p, STEP_START_S + PULSE_S)
    controls = np.array([pulse if k0 <= k < k1 else hover for k in range(n)])
    return Schedule(name, p, controls)


def verdict(plan: Schedule, h: History) -> tuple[bool, str]:
    """(as predicted?, one sentence) for a natural-response scenario flown into history h."""
    a = plan.params.airframe
    if plan.name == "thrust":
        v = h.volts_v[-1, 0]
        w_pred = math.sqrt(a.motor_bm_radps2_per_v * v / a.motor_am2_per_rad)  # motor steady state
        w_end = h.rotor_radps[-1].mean()
        acc_pred = 4.0 * a.thrust_coeff_b * w_end ** 2 / a.mass_kg - a.gravity_mps2
        acc = (h.vel_enu_mps[-1, 2] - h.vel_enu_mps[-2, 2]) / (h.t_s[-1] - h.t_s[-2])
        rise = h.pos_enu_m[-1, 2] - h.pos_enu_m[0, 2]
        ok = abs(w_end - w_pred) < 0.01 * w_pred and abs(acc - acc_pred) < 0.01 * abs(acc_pred) and rise > 0
        return ok, (f"thrust step: +{THRUST_STEP:.0%} voltage: rotors settled at {w_end:.1f} rad/s "
                    f"(motor model {w_pred:.1f}), climbing at {acc:.3f} m/s^2 (4 b W^2/m - g = {acc_pred:.3f}), "
                    f"z rose {rise:.2f} m; " + ("as the model predicts" if ok else "NOT as the model predicts"))
    axis = _AXIS[plan.name]
    mix = mixer_matrix(rotor_layout(a.frame, a.arm_length_m), a.thrust_coeff_b, a.drag_coeff_d)
    torque = (h.rotor_radps ** 2) @ mix[1 + axis]                       # U2, U3 or U4 from the rotor speeds
    inertia = (a.ixx_kgm2, a.iyy_kgm2, a.izz_kgm2)[axis]
    rate_pred = np.sum(0.5 * (torque[1:] + torque[:-1]) * np.diff(h.t_s)) / inertia   # Euler: I w' = U
    rate, angle = h.rates_radps_flu[-1, axis], math.degrees(h.euler_rad[-1, axis])
    rate_ok = abs(rate - rate_pred) < 0.02 * abs(rate_pred) and angle > 0
    if plan.name == "yaw":
        drift = float(np.linalg.norm(h.pos_enu_m[-1, :2] - h.pos_enu_m[0, :2]))
        ok = rate_ok and drift < 1e-3
        text = f"yaw pulse: psi rose to {angle:.2f} deg, the vehicle stayed within {drift * 1e3:.3f} mm horizontally"
    else:
        # positive roll lifts the left side (drift to -y); positive pitch tips the nose down (drift to +x)
        k, sign, label = (1, -1.0, "y") if plan.name == "roll" else (0, 1.0, "x")
        drift = h.pos_enu_m[-1, k] - h.pos_enu_m[0, k]
        ok = rate_ok and sign * drift > 0
        symbol = "phi" if plan.name == "roll" else "theta"
        text = f"{plan.name} pulse: {symbol} rose to {angle:.2f} deg, {label} drifted {drift:+.3f} m"
    text += (f", rate {math.degrees(rate):.2f} deg/s after the pulse (torque impulse / inertia: "
             f"{math.degrees(rate_pred):.2f}); " + ("as the model predicts" if ok else "NOT as the model predicts"))
    return ok, text
