"""Classic fixed-step fourth-order Runge-Kutta over state tuples (docs/model.md section 5).

Each of the four stages is a full model evaluation. After each step the model's constraint keeps
the state admissible (rotor speeds in [0, Wmax], the quaternion renormalised). Nothing here depends
on the state's layout beyond its length.
"""
from __future__ import annotations

import functools
import math

from .model import Backend, extensions, make_constraint, make_derivative, motor_drive
from .params import Params


@functools.cache
def _tuple_ops(n: int):
    """axpy(s, k, c) = s + c k and rk4_sum(s, c, k1..k4) = s + c (k1 + 2 k2 + 2 k3 + k4) over
    n-tuples, generated unrolled (a comprehension over 17 components costs twice as much)."""
    def unpack(name):
        return f"    {', '.join(f'{name}{i}' for i in range(n))}, = {name}\n"
    src = ("def axpy(s, k, c):\n" + unpack("s") + unpack("k")
           + f"    return ({', '.join(f's{i} + c * k{i}' for i in range(n))},)\n"
           + "def rk4_sum(s, c, a, b, d, e):\n" + "".join(unpack(x) for x in "sabde")
           + f"    return ({', '.join(f's{i} + c * (a{i} + 2.0 * b{i} + 2.0 * d{i} + e{i})' for i in range(n))},)\n")
    ns: dict = {}
    exec(src, ns)  # generated from the two templates above only
    return ns["axpy"], ns["rk4_sum"]


def rk4_step(f, s, h, drive, force):
    """One RK4 step of length h [s] of ds/dt = f(s, drive, force), inputs held over the step."""
    axpy, rk4_sum = _tuple_ops(len(s))
    hh = 0.5 * h
    k1 = f(s, drive, force)
    k2 = f(axpy(s, k1, hh), drive, force)
    k3 = f(axpy(s, k2, hh), drive, force)
    k4 = f(axpy(s, k3, h), drive, force)
    return rk4_sum(s, h / 6.0, k1, k2, k3, k4)


def make_frame_stepper(params: Params, be: Backend):
    """step(s, volts, t_s, wind) -> state after one frame of dt_s in equal substeps <= h_s.

    `volts` are the clamped motor voltages (one per rotor), held over the frame; `wind` is a
    WindField (or None), whose force is held over each substep and advanced after it.

    With the battery on the voltages are read as duty cycles c_i = (V_i - Vmin) / (Vmax - Vmin)
    of the pack's terminal voltage; with the air model `wind` is a vehicle.air.AirField whose
    velocity at the substep's start (time and position) is held over the substep. With any model
    beyond the paper's on, `_extended_stepper`; with none, the paper's stepper below, unchanged.
    """
    n = params.integration.substeps
    h = params.integration.dt_s / n
    air_model, _, battery_on, _ = extensions(params)
    if any(extensions(params)):
        return _extended_stepper(params, be, n, h, air_model, battery_on)
    f = make_derivative(params, be)
    constrain = make_constraint(params, be)
    still = (0.0, 0.0, 0.0)

    def step(s, volts, t_s, wind=None):
        drive = motor_drive(params, volts)
        for i in range(n):
            s = rk4_step(f, s, h, drive, wind.force_enu(t_s + i * h) if wind else still)
            if wind:
                wind.advance()
            s = constrain(s)
        return s

    return step


def _extended_stepper(params: Params, be: Backend, n: int, h: float, air_model: bool, battery_on: bool):
    """The stepper of the models beyond the paper: each substep one generated call (RK4 and the
    constraint, vehicle/extended.py), equal to rk4_step over make_reference_derivative then the
    constraint, to float rounding."""
    from .extended import build
    from .state import state_layout
    a = params.airframe
    _, substep, status, _ = build(params, be.sqrt is math.sqrt)
    vmin, span = a.vmin_v, a.vmax_v - a.vmin_v
    i_pos = state_layout(params).slices["pos_enu_m"]
    still = (0.0, 0.0, 0.0)
    duty = _duty_cycles(a.rotor_count, vmin, span)
    bm = a.motor_bm_radps2_per_v

    def step(s, volts, t_s, wind=None, pack=None):
        """pack: with the battery, its status at s if known (status(s)), else computed here."""
        command = duty(volts) if battery_on else tuple(bm * v for v in volts)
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
