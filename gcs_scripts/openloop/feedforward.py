"""Per-frame motor commands that fly a reference open loop, through the zero-order hold.

The vehicle holds each frame's voltages for dt and integrates the motors dW/dt = -Am2 W^2 + Bm V
with the same RK4 as the rest of the state, so the body sees, over frame k, the squared rotor
speeds at the RK4 stages, weighted 1/6, 2/6, 2/6, 1/6. All four inputs U1..U4 are linear in the
W_i^2, so matching each rotor's stage-weighted W_i^2 to the frame mean of the flat W_i^2 matches
the thrust and torque impulses of the frame. For each rotor and frame we therefore solve, by
Newton's method on the RK4 step written out, for the drive Bm V whose stage-weighted W^2 equals

    (1/dt) integral over the frame of W_ref(t)^2 dt   (3-point Gauss-Legendre, exact to degree 5)

starting from the rotor speed the vehicle really has (known exactly: the motors depend on nothing
but their voltages). V is then sent as float32 controls (wire.controls), and what rounding
and clamping lost of the impulse is carried into the next frame's target (first-order noise
shaping). This is the inverse motor model V = (dW/dt + Am2 W^2) / Bm made exact for the discrete
vehicle; taking dW/dt at each frame's midpoint instead leaves 50 um (line) and 10 um (circle) RMS,
and sending those voltages through float32 without the carry leaves about 1 mm.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle import Params

from .flatness import flat_state
from wire.controls import controls_from_volts, wire_volts
from wire.params import as_param_set

_GL_NODES = np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
_GL_WEIGHTS = np.array([5.0, 8.0, 5.0]) / 18.0  # sum 1: a mean over the frame
NEWTON_ITERATIONS = 4


@dataclass(frozen=True)
class Feedforward:
    """Open-loop commands for frames k = 0..K-1 (t_k = k dt) and the reference at t_0..t_K."""

    params: Params              # the input params with the initial state on the reference (float32 as on the wire)
    controls: np.ndarray        # (K, 4) float32, the wire's HIL_ACTUATOR_CONTROLS.controls[0..3]
    volts_v: np.ndarray         # (K, 4) the voltages these controls apply, V
    rotor_radps: np.ndarray     # (K + 1, 4) rotor speeds the vehicle will have at t_k (predicted exactly)
    reference_enu_m: np.ndarray  # (K + 1, 3) p_ref(t_k)
    clamped_frames: int         # frames in which a wanted voltage lay outside [Vmin, Vmax]


def feedforward(reference, params: Params, n_frames: int) -> Feedforward:
    """The commands that fly `reference` for n_frames frames; raises flatness.LimitError."""
    a = params.airframe
    dt = params.integration.dt_s
    t_k = np.arange(n_frames + 1) * dt
    at_k = flat_state(reference, params, t_k)
    t_gl = ((np.arange(n_frames)[:, None] + 0.5 * (1.0 + _GL_NODES)) * dt).ravel()
    w_gl = flat_state(reference, params, t_gl).rotor_radps.reshape(n_frames, 3, 4)
    target_sq = np.einsum("j,kji->ki", _GL_WEIGHTS, w_gl ** 2)

    on_ref = params.replace("initial",
                            pos_enu_m=as_param_set(at_k.pos_enu_m[0]), vel_enu_mps=as_param_set(at_k.vel_enu_mps[0]),
                            euler_rad=as_param_set(at_k.euler_rad[0]),
                            rates_radps_flu=as_param_set(at_k.rates_radps_flu[0]),
                            rotor_radps=as_param_set(at_k.rotor_radps[0]))
    volts = np.empty((n_frames, 4))
    rotors = np.empty((n_frames + 1, 4))
    rotors[0] = on_ref.initial.rotor_radps
    wanted_outside = np.zeros(n_frames, dtype=bool)
    motor = _MotorFrame(params)
    for i in range(4):
        w, carry = rotors[0, i], 0.0
        for k in range(n_frames):
            target = target_sq[k, i] + carry
            drive = a.motor_am2_per_rad * target  # the steady state as first guess
            for _ in range(NEWTON_ITERATIONS):
                _, mean_sq, slope = motor(w, drive)
                drive -= (mean_sq - target) / slope
            wanted = drive / a.motor_bm_radps2_per_v
            wanted_outside[k] |= not a.vmin_v <= wanted <= a.vmax_v
            v = float(wire_volts([wanted], a)[0])  # what the SITL applies for its float32 control
            w_next, mean_sq, _ = motor(w, a.motor_bm_radps2_per_v * v)
            volts[k, i], rotors[k + 1, i] = v, w_next
            carry = target - mean_sq
            w = w_next
    return Feedforward(on_ref, controls_from_volts(volts, a), volts, rotors, at_k.pos_enu_m,
                       int(wanted_outside.sum()))


class _MotorFrame:
    """One frame of one motor exactly as the vehicle's RK4 integrates it (same operations, so the
    same bits), with the stage-weighted W^2 the body sees and its derivative by the drive."""

    def __init__(self, params: Params):
        n = params.integration.substeps
        self.n, self.h = n, params.integration.dt_s / n
        self.am2, self.wmax = params.airframe.motor_am2_per_rad, params.airframe.wmax_radps

    def __call__(self, w: float, drive: float) -> tuple[float, float, float]:
        """(W at the frame's end [rad/s], mean stage-weighted W^2 [(rad/s)^2], its d/d(drive))."""
        am2, h, hh, h6 = self.am2, self.h, 0.5 * self.h, self.h / 6.0
        dw = 0.0  # dW/d(drive) along the frame
        total, dtotal = 0.0, 0.0
        for _ in range(self.n):
            k1 = drive - am2 * (w * w)
            w2 = w + hh * k1
            k2 = drive - am2 * (w2 * w2)
            w3 = w + hh * k2
            k3 = drive - am2 * (w3 * w3)
            w4 = w + h * k3
            k4 = drive - am2 * (w4 * w4)
            dk1 = 1.0 - 2.0 * am2 * w * dw
            dw2 = dw + hh * dk1
            dk2 = 1.0 - 2.0 * am2 * w2 * dw2
            dw3 = dw + hh * dk2
            dk3 = 1.0 - 2.0 * am2 * w3 * dw3
            dw4 = dw + h * dk3
            dk4 = 1.0 - 2.0 * am2 * w4 * dw4
            total += (w * w + 2.0 * w2 * w2 + 2.0 * w3 * w3 + w4 * w4) / 6.0
            dtotal += (w * dw + 2.0 * w2 * dw2 + 2.0 * w3 * dw3 + w4 * dw4) / 3.0
            w_next = w + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            dw_next = dw + h6 * (dk1 + 2.0 * dk2 + 2.0 * dk3 + dk4)
            w, dw = min(max(w_next, 0.0), self.wmax), (dw_next if 0.0 < w_next < self.wmax else 0.0)
        return w, total / self.n, dtotal / self.n
