"""The excitation flight's commands (docs/identification.md section 2): a stabilised hover at 2 m
(the reference controller, gcs_scripts.control) with layered multisines faded in over FADE_S.

- position multisines (ENU, m): x and y at interleaved frequencies give pitch and roll (tilt
  ~ a / g, within about 12 deg), z the collective (within 0.3 m);
- a yaw-rate multisine (the reference yaw), so that the products q r, p r and the rotor
  gyroscopic terms show;
- small per-motor voltage pulses added to the controller's voltages, one motor at a time, which
  decorrelate the four rotors from the controller's mixer.
Each sine is sum_i A_i sin(w_i t + phase_i) times the smoothstep fade; derivatives in closed form
(Leibniz's rule), so the controller gets an exact flat output.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from vehicle import Params

from ..control.geometric import GeometricController
from ..control.interface import FlatOutput
from ..references import ORDERS, smoothstep7

HOVER_ENU_M = (0.0, 0.0, 2.0)
DURATION_S = 40.0
FADE_S = 4.0
PULSE_V = 0.08
"""Per-motor pulse height, V (about 4 % of the hover voltage)."""
PULSE_FRAMES = 4
PULSE_PERIOD_S = 0.37


@dataclass(frozen=True)
class Multisine:
    """sum_i amp_i sin(2 pi f_i t + phase_i) faded in by smoothstep7(t / FADE_S)."""

    freqs_hz: tuple[float, ...]
    amps: tuple[float, ...]
    phases_rad: tuple[float, ...]

    def derivatives(self, t: np.ndarray, orders: int = ORDERS) -> np.ndarray:
        """(orders, len(t)) the signal and its time derivatives."""
        fade = smoothstep7(t / FADE_S)[:orders] / FADE_S ** np.arange(orders)[:, None]
        raw = np.zeros((orders, t.size))
        for f, a, ph in zip(self.freqs_hz, self.amps, self.phases_rad):
            w = 2 * math.pi * f
            for n in range(orders):
                raw[n] += a * w ** n * np.sin(w * t + ph + n * math.pi / 2)
        return np.stack([sum(math.comb(n, j) * fade[j] * raw[n - j] for j in range(n + 1)) for n in range(orders)])


def _acc_sines(freqs, acc_mps2, phases) -> Multisine:
    """Position sines whose accelerations have amplitude acc_mps2 each."""
    return Multisine(freqs, tuple(acc_mps2 / (2 * math.pi * f) ** 2 for f in freqs), phases)


X = _acc_sines((0.3, 0.7, 1.3, 2.1), 0.35, (0.0, 1.1, 2.3, 0.4))
Y = _acc_sines((0.4, 0.9, 1.7, 2.5), 0.35, (0.7, 2.9, 0.2, 1.6))
Z = _acc_sines((0.25, 0.6, 1.1, 1.9), 0.3, (1.3, 0.5, 2.2, 0.9))
YAW_RATE = Multisine((0.1, 0.3, 0.55), (0.35, 0.3, 0.2), (0.0, 1.7, 0.6))
"""rad/s; the yaw angle is its integral, yaw(0) = 0."""


@dataclass(frozen=True)
class Excitation:
    """The reference (flat outputs) and the per-motor pulses of the excitation flight."""

    duration_s: float = DURATION_S
    dt_s: float = 0.01

    @property
    def n_frames(self) -> int:
        return round(self.duration_s / self.dt_s)

    def flat_outputs(self) -> list[FlatOutput]:
        """The flat output at t_0 .. t_(K-1)."""
        t = np.arange(self.n_frames) * self.dt_s
        pos = np.stack([s.derivatives(t) for s in (X, Y, Z)], axis=-1) + np.array(HOVER_ENU_M) * (np.arange(ORDERS) == 0)[:, None, None]
        rate = YAW_RATE.derivatives(t, 2)
        yaw = np.cumsum(np.concatenate([[0.0], 0.5 * (rate[0][1:] + rate[0][:-1]) * self.dt_s]))
        d = pos.transpose(1, 0, 2).tolist()
        return [FlatOutput(*map(tuple, frame), yaw_rad=float(y), yaw_rate_radps=float(r), yaw_acc_radps2=float(a))
                for frame, y, r, a in zip(d, yaw, rate[0], rate[1])]

    def pulses_v(self) -> np.ndarray:
        """(K, 4) voltages added to the controller's: +-PULSE_V for PULSE_FRAMES frames, one motor in
        turn every PULSE_PERIOD_S after the fade (signs from a seeded generator: deterministic)."""
        out = np.zeros((self.n_frames, 4))
        signs = np.random.default_rng(0).choice((-1.0, 1.0), size=self.n_frames)
        k0, step = round(FADE_S / self.dt_s), round(PULSE_PERIOD_S / self.dt_s)
        for n, k in enumerate(range(k0, self.n_frames - PULSE_FRAMES, step)):
            out[k:k + PULSE_FRAMES, n % 4] = PULSE_V * signs[n]
        return out


class ExcitationController:
    """The reference controller flying the excitation, plus the pulses: the controller interface
    (gcs_scripts.control.interface); `reference` is ignored, the excitation's own is flown."""

    def __init__(self, params: Params, excitation: Excitation = Excitation()):
        self.inner = GeometricController(params)
        self.flat = excitation.flat_outputs()
        self.pulses = excitation.pulses_v().tolist()
        self.dt_s = excitation.dt_s

    def reset(self) -> None:
        self.inner.reset()

    def update(self, t_s, state, reference=None):
        k = round(t_s / self.dt_s)
        volts = self.inner.update(t_s, state, self.flat[k])
        return tuple(v + p for v, p in zip(volts, self.pulses[k]))


def initial_params(believed: Params) -> Params:
    """The INIT_* of the excitation: at rest at HOVER_ENU_M, rotors at the believed hover speed."""
    from vehicle import hover_rotor_speed_radps
    w = hover_rotor_speed_radps(believed.airframe)
    return dataclasses.replace(believed, initial=dataclasses.replace(believed.initial, pos_enu_m=HOVER_ENU_M,
                                                                      rotor_radps=(w,) * believed.airframe.rotor_count))
