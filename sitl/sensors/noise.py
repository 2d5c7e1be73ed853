"""White noise and constant bias shared by the sensor models.

A sensor's white noise is given as a density (unit/sqrt(Hz)), so that its standard deviation per
sample follows the sample period: std = density / sqrt(dt) (dt in s). Halving dt multiplies the
per-sample std by sqrt(2) and keeps the noise power in any frequency band the same.
"""
from __future__ import annotations

import math

import numpy as np


def std_per_sample(density: float, dt_s: float) -> float:
    """Standard deviation of one sample of white noise of `density` sampled every `dt_s` seconds."""
    return density / math.sqrt(dt_s)


def density_for_std(std: float, dt_s: float) -> float:
    """The density whose samples every `dt_s` seconds have standard deviation `std`."""
    return std * math.sqrt(dt_s)


def measure(rng: np.random.Generator, truth, bias, density: float, dt_s: float) -> tuple[float, ...]:
    """truth + bias + white noise, component-wise; a tuple of floats."""
    noise = rng.normal(0.0, std_per_sample(density, dt_s), len(truth))
    return tuple(float(t + b + n) for t, b, n in zip(truth, bias, noise))
