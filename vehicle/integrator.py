"""Classic fixed-step fourth-order Runge-Kutta over state tuples (docs/model.md section 5).

Each of the four stages is a full model evaluation. After each step the model's constraint keeps
the state admissible (rotor speeds in [0, Wmax], the quaternion renormalised). Nothing here depends
on the state's layout beyond its length.
"""
from __future__ import annotations

import functools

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
    velocity at the substep's start (time and position) is held over the substep. With neither,
    the paper's stepper below, unchanged.
    """
    f = make_derivative(params, be)
    constrain = make_constraint(params, be)
    n = params.integration.substeps
    h = params.integration.dt_s / n
    still = (0.0, 0.0, 0.0)
    air_model, _, battery_on, _ = extensions(params)
    if air_model or battery_on:
        return _extended_stepper(params, f, constrain, n, h, air_model, battery_on)

    def step(s, volts, t_s, wind=None):
        drive = motor_drive(params, volts)
        for i in range(n):
            s = rk4_step(f, s, h, drive, wind.force_enu(t_s + i * h) if wind else still)
            if wind:
                wind.advance()
            s = constrain(s)
        return s

    return step


def _extended_stepper(params: Params, f, constrain, n: int, h: float, air_model: bool, battery_on: bool):
    from .state import state_layout
    a = params.airframe
    vmin, span = a.vmin_v, a.vmax_v - a.vmin_v
    pos = state_layout(params).slices["pos_enu_m"]
    still = (0.0, 0.0, 0.0)

    def step(s, volts, t_s, wind=None):
        command = tuple((v - vmin) / span for v in volts) if battery_on else motor_drive(params, volts)
        for i in range(n):
            if air_model:
                ext = wind.update(t_s + i * h, s[pos])
            else:
                ext = wind.force_enu(t_s + i * h) if wind else still
            s = rk4_step(f, s, h, command, ext)
            if wind:
                wind.advance()
            s = constrain(s)
        return s

    return step
