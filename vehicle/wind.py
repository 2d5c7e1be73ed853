"""Wind: the force the air applies to the vehicle, N, world frame ENU (docs/model.md section 7).

F_w(t) = F_random + F_gust(t).
- F_random: per axis a first-order Gauss-Markov process, stationary std sigma and time constant
  tau, advanced once per integration step h: w[k+1] = a w[k] + sigma sqrt(1 - a^2) n[k+1],
  a = exp(-h / tau), started stationary (w[0] = sigma n[0]); held constant within the step.
- F_gust(t) = (Gx, Gy, Gz) sin^2(pi (t - t0) / (t1 - t0)) on [t0, t1], zero outside.

The normal deviates come from injected numpy Generators, one per vehicle, drawn in blocks; the
sequence a Generator yields does not depend on the block size, so one vehicle here and the same
seed inside a batch see the same force, bit for bit.
"""
from __future__ import annotations

import math

import numpy as np

from .params import Wind

_BLOCK = 1024
"""Steps of deviates drawn at once, at most; a batch draws fewer, BLOCK_VALUES in all."""
BLOCK_VALUES = 1 << 16
"""Deviates drawn at once by a batch, all vehicles together (a batch's first block is drawn when it
is built, with the wind off too: a fleet's batch engines of 1000 vehicles are built in a flight)."""


def gust_force_enu(p: Wind, t_s: float) -> tuple[float, float, float]:
    """The deterministic gust at time t_s, N, ENU."""
    if not p.gust_enabled or not p.gust_t0_s <= t_s <= p.gust_t1_s:
        return (0.0, 0.0, 0.0)
    s = math.sin(math.pi * (t_s - p.gust_t0_s) / (p.gust_t1_s - p.gust_t0_s))
    s2 = s * s
    return (p.gust_x_n * s2, p.gust_y_n * s2, p.gust_z_n * s2)


class WindField:
    """Wind for one vehicle (`rngs` a Generator: components are floats) or a batch (`rngs` a list
    of N Generators: components are (N,) arrays)."""

    def __init__(self, p: Wind, h_s: float, rngs):
        self.batch = isinstance(rngs, (list, tuple))
        self._rngs = list(rngs) if self.batch else [rngs]
        self.block_steps = max(16, min(_BLOCK, BLOCK_VALUES // (3 * len(self._rngs))))
        """Steps of deviates drawn at once (each vehicle's stream is the same whatever it is)."""
        self._k = self.block_steps
        self._noise = None
        self.set_params(p, h_s)
        n0 = self._next_noise()
        self.random_enu = tuple(self.p.sigma_n * n for n in n0)

    def set_params(self, p: Wind, h_s: float) -> None:
        """New wind parameters from the next step on; the random state carries over."""
        self.p = p
        self._a = math.exp(-h_s / p.tau_s)
        self._b = p.sigma_n * math.sqrt(1.0 - self._a * self._a)

    def _next_noise(self):
        if self._k == self.block_steps:
            block = np.stack([g.standard_normal((self.block_steps, 3)) for g in self._rngs], axis=-1)
            self._noise = block if self.batch else block[..., 0].tolist()
            self._k = 0
        n = self._noise[self._k]
        self._k += 1
        return n

    def force_enu(self, t_s: float):
        """The force over the step that starts at t_s: random part plus the gust at t_s."""
        if not self.p.enabled:
            return (0.0, 0.0, 0.0)
        gx, gy, gz = gust_force_enu(self.p, t_s)
        if not self.p.random_enabled:
            return (gx, gy, gz)
        rx, ry, rz = self.random_enu
        return (rx + gx, ry + gy, rz + gz)

    def advance(self) -> None:
        """Move the random part on by one integration step (nothing to do while it is switched off)."""
        if not (self.p.enabled and self.p.random_enabled):
            return
        n = self._next_noise()
        a, b = self._a, self._b
        rx, ry, rz = self.random_enu
        self.random_enu = (a * rx + b * n[0], a * ry + b * n[1], a * rz + b * n[2])
