"""Reference trajectories of the paper (docs/model.md section 8), with analytic derivatives.

A reference gives the position p_ref(t) (m, world frame ENU) and its first four time derivatives
(velocity, acceleration, jerk, snap) in closed form: the flatness feedforward needs the snap, and
four cascaded finite differences of the position would drown in round-off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ORDERS = 5
"""Derivatives returned: orders 0 (position) .. 4 (snap)."""


def smoothstep7(u: np.ndarray) -> np.ndarray:
    """s(u) = 35u^4 - 84u^5 + 70u^6 - 20u^7 and its derivatives d^k s/du^k, k = 0..4: (5, *u.shape).

    s rests at 0 before u = 0 and at 1 after u = 1, with zero derivatives up to the third at both
    ends; the 4th jumps there and is taken right-continuous (its value just after u), as a frame
    starting at u sees it."""
    u_raw = np.asarray(u, dtype=float)
    inside = (u_raw >= 0.0) & (u_raw < 1.0)
    u = np.clip(u_raw, 0.0, 1.0)
    s = u ** 4 * (35.0 - 84.0 * u + 70.0 * u ** 2 - 20.0 * u ** 3)
    s1 = 140.0 * u ** 3 * (1.0 - u) ** 3
    s2 = 420.0 * u ** 2 * (1.0 - u) ** 2 * (1.0 - 2.0 * u)
    s3 = 840.0 * u * (1.0 - u) * (1.0 - 5.0 * u + 5.0 * u ** 2)
    s4 = 840.0 * (1.0 - 12.0 * u + 30.0 * u ** 2 - 20.0 * u ** 3)
    return np.stack([s, s1 * inside, s2 * inside, s3 * inside, s4 * inside])


@dataclass(frozen=True)
class Line:
    """p_ref(t) = p0 + (p1 - p0) s(t / T), s the 7th-order smoothstep; at rest before 0 and after T."""

    start_enu_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    end_enu_m: tuple[float, float, float] = (3.0, 0.0, 1.4)
    duration_s: float = 14.0

    def derivatives(self, t_s) -> np.ndarray:
        """(5, len(t), 3): position [m], velocity [m/s], acceleration [m/s^2], jerk, snap; ENU."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        T = self.duration_s
        s = smoothstep7(t / T)
        p0, delta = np.array(self.start_enu_m), np.array(self.end_enu_m) - np.array(self.start_enu_m)
        out = s[:, :, None] * delta / (T ** np.arange(ORDERS))[:, None, None]
        out[0] += p0
        return out


@dataclass(frozen=True)
class Circle:
    """Horizontal circle, counter-clockwise seen from above, starting at (cx + r, cy, z):
    p_ref(t) = (cx + r cos wt, cy + r sin wt, z), w = 2 pi / period."""

    radius_m: float = 0.8
    altitude_m: float = 1.2
    period_s: float = 16.0
    duration_s: float = 16.0
    centre_en_m: tuple[float, float] = (0.0, 0.0)

    def derivatives(self, t_s) -> np.ndarray:
        """(5, len(t), 3): position [m] and its derivatives up to the snap; ENU."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        w = 2.0 * math.pi / self.period_s
        out = np.zeros((ORDERS, t.size, 3))
        for k in range(ORDERS):
            phase = w * t + k * math.pi / 2.0  # d^k/dt^k cos(wt) = w^k cos(wt + k pi/2)
            out[k, :, 0] = self.radius_m * w ** k * np.cos(phase)
            out[k, :, 1] = self.radius_m * w ** k * np.sin(phase)
        out[0, :, 0] += self.centre_en_m[0]
        out[0, :, 1] += self.centre_en_m[1]
        out[0, :, 2] = self.altitude_m
        return out


@dataclass(frozen=True)
class Takeoff:
    """Vertical flight from the ground at (x, y, 0): up to `height_m` over `climb_s` (7th-order
    smoothstep), hold, down to 0 over `land_s` from `land_start_s`, then at rest: duration_s."""

    height_m: float = 1.0
    climb_s: float = 3.0
    land_start_s: float = 8.0
    land_s: float = 3.0
    duration_s: float = 12.0

    def derivatives(self, t_s) -> np.ndarray:
        """(5, len(t), 3): position [m] and its derivatives up to the snap; ENU."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        up = smoothstep7(t / self.climb_s) / (self.climb_s ** np.arange(ORDERS))[:, None]
        down = smoothstep7((t - self.land_start_s) / self.land_s) / (self.land_s ** np.arange(ORDERS))[:, None]
        out = np.zeros((ORDERS, t.size, 3))
        out[:, :, 2] = self.height_m * (up - down)
        return out
