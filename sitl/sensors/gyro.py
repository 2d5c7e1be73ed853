"""Gyroscope: the body angular rates, FRD, rad/s.

The default noise is jMAVSim's (0.01 rad/s per 250 Hz sample), ten times the step of PX4's
simulated gyroscope FIFO (2000 deg/s / 32768 = 0.00107 rad/s).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle import frames

from .noise import density_for_std, measure


@dataclass(frozen=True)
class GyroParams:
    noise_density_radps_rthz: float = density_for_std(0.01, 0.004)
    """White noise density, rad/s/sqrt(Hz) (0.000632: 0.01 rad/s per sample at 250 Hz)."""
    bias_radps_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Gyroscope:
    def __init__(self, params: GyroParams, rng: np.random.Generator):
        self.params = params
        self._rng = rng

    def sample_radps_frd(self, rates_radps_flu, dt_s: float, noise_scale: float = 1.0) -> tuple[float, float, float]:
        """One reading from the true body rates (rad/s, FLU) over a sample period of dt_s, the
        white noise times noise_scale."""
        p = self.params
        return measure(self._rng, frames.flu_to_frd(rates_radps_flu), p.bias_radps_frd,
                       p.noise_density_radps_rthz * noise_scale, dt_s)
