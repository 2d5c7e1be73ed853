"""Accelerometer: the body specific force averaged over the frame, FRD, m/s^2.

At rest and level it reads (0, 0, -g): the specific force is the reaction to gravity, pointing up,
which is -z in FRD. The default noise is jMAVSim's (0.05 m/s^2 per 250 Hz sample), ten times the
step of PX4's simulated accelerometer FIFO (g / 2048 = 0.0048 m/s^2).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle import frames

from .noise import density_for_std, measure


@dataclass(frozen=True)
class AccelParams:
    noise_density_mps2_rthz: float = density_for_std(0.05, 0.004)
    """White noise density, m/s^2/sqrt(Hz) (0.00316: 0.05 m/s^2 per sample at 250 Hz)."""
    bias_mps2_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Accelerometer:
    def __init__(self, params: AccelParams, rng: np.random.Generator):
        self.params = params
        self._rng = rng

    def sample_mps2_frd(self, specific_force_mps2_flu, dt_s: float, noise_scale: float = 1.0) -> tuple[float, float, float]:
        """One reading from the true specific force (m/s^2, FLU) over a sample period of dt_s, the
        white noise times noise_scale."""
        p = self.params
        return measure(self._rng, frames.flu_to_frd(specific_force_mps2_flu), p.bias_mps2_frd,
                       p.noise_density_mps2_rthz * noise_scale, dt_s)
