"""Classic fixed-step fourth-order Runge-Kutta over state tuples (docs/model.md section 5).

`rk4_step` is RK4 written plainly over any derivative (the model's, vehicle.model.make_derivative,
in the tests and the identification); `make_frame_stepper` is what the simulation runs: each
substep one call of the generated RK4 substep and constraint (vehicle/extended.py), equal to
`rk4_step` over the model's derivative and then the constraint (rotor speeds in [0, Wmax], the
quaternion renormalised), to float rounding.
"""
from __future__ import annotations

import functools

from .extended import build
from .model import FLOAT, Backend, extensions
from .params import Params
from .state import state_layout


def rk4_step(f, s, h, command, ext):
    """One RK4 step of length h [s] of ds/dt = f(s, command, ext), the inputs held over the step."""
    hh = 0.5 * h
    k1 = f(s, command, ext)
    k2 = f(tuple(x + hh * k for x, k in zip(s, k1)), command, ext)
    k3 = f(tuple(x + hh * k for x, k in zip(s, k2)), command, ext)
    k4 = f(tuple(x + h * k for x, k in zip(s, k3)), command, ext)
    c = h / 6.0
    return tuple(x + c * (a + 2.0 * b + 2.0 * d + e) for x, a, b, d, e in zip(s, k1, k2, k3, k4))


def make_frame_stepper(params: Params, be: Backend, in_place: bool = True, rotors=None):
    """step(s, volts, t_s, wind[, pack]) -> state after one frame of dt_s in equal substeps <= h_s.

    `volts` are the clamped motor voltages (one per rotor), held over the frame; `wind` is a
    WindField (or None), whose force is held over each substep and advanced after it. With the
    battery on the voltages are read as duty cycles c_i = (V_i - Vmin) / (Vmax - Vmin) of the
    pack's terminal voltage, and `pack` is its status at s if known; with the air model `wind` is a
    vehicle.air.AirField whose velocity at the substep's start (time and position) is held over
    the substep. `in_place`: for arrays, the generated code's form (vehicle.extended.build);
    `rotors`: the rotor faults acting (vehicle.faults.RotorFaults, None: none)."""
    n = params.integration.substeps
    h = params.integration.dt_s / n
    air_model, _, battery_on, _ = extensions(params)
    a = params.airframe
    substep, status, _ = build(params, be is FLOAT, in_place, rotors)
    i_pos = state_layout(params).slices["pos_enu_m"]
    still = (0.0, 0.0, 0.0)
    duty = _duty_cycles(a.rotor_count, a.vmin_v, a.vmax_v - a.vmin_v)
    bm = a.motor_bm_radps2_per_v

    def step(s, volts, t_s, wind=None, pack=None):
        command = duty(volts) if battery_on else tuple([bm * v for v in volts])
        for i in range(n):
            if air_model:
                ext = wind.update(t_s + i * h, s[i_pos])
            else:
                ext = wind.force_enu(t_s + i * h) if wind else still
            if battery_on:
                s = substep(s, command, ext, pack or status(s))
                pack = None
            else:
                s = substep(s, command, ext)
            if wind:
                wind.advance()
        return s

    return step


@functools.cache
def _duty_cycles(n: int, vmin: float, span: float):
    """duty(volts) -> each (V_i - vmin) / span, generated unrolled for n rotors."""
    names = ", ".join(f"v{i}" for i in range(n)) + ","
    src = (f"def duty(volts):\n    {names} = volts\n"
           f"    return ({', '.join(f'(v{i} - {vmin!r}) / {span!r}' for i in range(n))},)\n")
    ns: dict = {}
    exec(src, ns)  # generated from the template above only
    return ns["duty"]
