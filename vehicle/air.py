"""Wind as air velocity, m/s, ENU (docs/model.md section 13): mean wind with an optional profile,
Dryden turbulence and a 1-cosine discrete gust.

    v_air(t, p) = s(z) e + T(t) + G(t)

- Mean: speed S at ref_alt along the downwind unit vector e (WIND_DIR says where it comes from,
  vehicle.frames.wind_from_bearing_to_enu), scaled by the profile s(z)/S: 1 (uniform),
  (z / z_ref)^alpha (power law) or ln(z / z0) / ln(z_ref / z0) (log law), zero at and below the
  ground (z <= 0, resp. z <= z0).
- Dryden turbulence (MIL-F-8785C, low altitude h in ft, 10 <= h <= 1000): sigma_w = WIND_TURB,
  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4, L_w = h, L_u = L_v = h / (0.177 +
  0.000823 h)^1.2, frozen at the turbulence altitude turb_alt; the filters' time constants are
  T = L / V with V = max(mean speed at turb_alt, 1 m/s). Longitudinal u along e, lateral v to its
  left, vertical w up. u is the first-order filter (Phi_u = sigma^2 2L/(pi V) / (1 + (L w / V)^2)),
  v and w the second-order ones (Phi = sigma^2 L/(pi V) (1 + 3 (L w/V)^2) / (1 + (L w/V)^2)^2), each
  driven by white noise and discretised EXACTLY at the step h (the state transition exp(A h) and
  the noise covariance integral_0^h exp(A s) B B^T exp(A s)^T ds, Cholesky-factored), started
  stationary, so the samples have the continuous process's covariance at every lag.
- Gust G(t): MIL-F-8785C's 1-cosine, peak vector (gust_x, gust_y, gust_z) ENU: rising as
  (1 - cos(pi tau / R)) / 2 over R = gust_rise from t0, held gust_hold, falling as the mirror image.

`AirField.update(t_s, pos_enu_m) -> air velocity` (held over the integration step that starts at
t_s; RotorPy's wind.update(t, position) interface) and `advance()` once after each step. The
normal deviates come from injected numpy Generators, one per vehicle, drawn in blocks (5 per step:
u, v's two states, w's two), so a batch member equals its single run bit for bit.
"""
from __future__ import annotations

import math

import numpy as np

from . import frames
from .params import Air

_BLOCK = 1024
"""Steps of deviates drawn at once, at most; a batch draws fewer, BLOCK_VALUES in all."""
BLOCK_VALUES = 1 << 23
"""Deviates held at once by a batch, all vehicles together (64 MiB)."""
_CHUNK = 64
"""Vehicles whose deviates are drawn, then transposed into the block, together."""
_FT = 0.3048
V_MIN_MPS = 1.0
"""Lowest airspeed of the frozen-turbulence time scales T = L / V, m/s (a hovering vehicle in calm air)."""


def profile_factor(p: Air, z_m: float) -> float:
    """s(z) / S for one float height (the mean wind's profile)."""
    if p.profile == "uniform":
        return 1.0
    if p.profile == "power":
        return (max(z_m, 0.0) / p.ref_alt_m) ** p.power_exp
    return math.log(max(z_m, p.roughness_m) / p.roughness_m) / math.log(p.ref_alt_m / p.roughness_m)


def dryden_scales(p: Air) -> tuple[tuple[float, float, float], tuple[float, float, float], float]:
    """((sigma_u, sigma_v, sigma_w) m/s, (L_u, L_v, L_w) m, V m/s) of the low-altitude model."""
    h_ft = min(max(p.turb_alt_m / _FT, 10.0), 1000.0)
    k = 0.177 + 0.000823 * h_ft
    sw = p.turb_sigma_mps
    su = sw / k ** 0.4
    lu = h_ft / k ** 1.2 * _FT
    lw = h_ft * _FT
    v = max(p.speed_mps * profile_factor(p, p.turb_alt_m), V_MIN_MPS)
    return (su, su, sw), (lu, lu, lw), v


def dryden_psd(sigma: float, length_m: float, v_mps: float, omega, axis: str):
    """The one-sided Dryden PSD Phi(omega), (m/s)^2 per rad/s, integral over omega >= 0 = sigma^2."""
    x = length_m * np.asarray(omega) / v_mps
    if axis == "u":
        return sigma * sigma * 2.0 * length_m / (math.pi * v_mps) / (1.0 + x * x)
    return sigma * sigma * length_m / (math.pi * v_mps) * (1.0 + 3.0 * x * x) / (1.0 + x * x) ** 2


_GAUSS_24 = tuple(zip(*np.polynomial.legendre.leggauss(24)))
"""24-point Gauss-Legendre nodes and weights on [-1, 1] (computed once: a PARAM_SET reuses them)."""


def second_order_discrete(t_s: float, sigma: float, h_s: float):
    """Exact discretisation of y = g (c0 x1 + c1 x2), x'' + (2/T) x' + x / T^2 = white noise (unit
    intensity), i.e. the Dryden v/w filter (1 + sqrt3 T s) / (1 + T s)^2 scaled to variance sigma^2.
    Returns (Phi 2x2, L 2x2 lower Cholesky factor of the step's noise covariance, stationary std of
    x1 and x2, output row (g c0, g c1))."""
    T = t_s
    def expm(tau):
        e = math.exp(-tau / T)
        return np.array([[e * (1 + tau / T), e * tau], [-e * tau / T ** 2, e * (1 - tau / T)]])
    q = np.zeros((2, 2))
    for x, w in _GAUSS_24:
        tau = 0.5 * h_s * (x + 1.0)
        gcol = expm(tau)[:, 1]
        q += 0.5 * h_s * w * np.outer(gcol, gcol)
    l11 = math.sqrt(q[0, 0])
    l21 = q[1, 0] / l11
    l22 = math.sqrt(max(q[1, 1] - l21 * l21, 0.0))
    g = sigma * math.sqrt(T)  # var(c0 x1 + c1 x2) = 1 / T at stationarity
    return (expm(h_s), np.array([[l11, 0.0], [l21, l22]]), (math.sqrt(T ** 3 / 4), math.sqrt(T / 4)),
            (g / T ** 2, g * math.sqrt(3.0) / T))


def gust_shape(p: Air, t_s: float) -> float:
    """The 1-cosine gust's fraction of its peak at t_s, 0..1."""
    tau = t_s - p.gust_t0_s
    r, hold = p.gust_rise_s, p.gust_hold_s
    if tau <= 0.0 or tau >= 2.0 * r + hold:
        return 0.0
    if tau < r:
        return 0.5 * (1.0 - math.cos(math.pi * tau / r))
    if tau <= r + hold:
        return 1.0
    return 0.5 * (1.0 + math.cos(math.pi * (tau - r - hold) / r))


class AirField:
    """Air velocity for one vehicle (`rngs` a Generator: floats) or a batch (a list of N
    Generators: (N,) arrays)."""

    def __init__(self, p: Air, h_s: float, rngs):
        self.batch = isinstance(rngs, (list, tuple))
        self._rngs = list(rngs) if self.batch else [rngs]
        self.block_steps = max(16, min(_BLOCK, BLOCK_VALUES // (5 * len(self._rngs))))
        """Steps of turbulence deviates drawn at once (each vehicle's stream is the same whatever it is)."""
        self._k = self.block_steps
        self._noise = None
        self.turb_enu = (0.0, 0.0, 0.0)
        self._x = None
        self.set_params(p, h_s)

    def set_params(self, p: Air, h_s: float) -> None:
        """New air parameters from the next step on; the turbulence filters' states carry over
        (started stationary when turbulence is first switched on)."""
        self.p = p
        self._h = h_s
        ex, ey, _ = frames.wind_from_bearing_to_enu(1.0, p.dir_deg)
        self._e = (ex, ey)
        self._mean = (p.speed_mps * ex, p.speed_mps * ey)
        self._turb = p.turb_sigma_mps > 0.0
        if self._turb:
            (su, sv, sw), (lu, lv, lw), v = dryden_scales(p)
            a = math.exp(-h_s * v / lu)
            self._u = (a, su * math.sqrt(1.0 - a * a))
            self._v = self._flat(second_order_discrete(lv / v, sv, h_s))
            self._w = self._flat(second_order_discrete(lw / v, sw, h_s))
            self._su = su
            if self._x is None:
                n = self._next_noise()
                (s1v, s2v), (s1w, s2w) = self._v[9], self._w[9]
                self._x = (su * n[0], s1v * n[1], s2v * n[2], s1w * n[3], s2w * n[4])
                self._output()
        else:
            self._x = None
            self.turb_enu = (0.0, 0.0, 0.0)

    @staticmethod
    def _flat(disc):
        phi, l, std, out = disc
        return (*phi.ravel().tolist(), float(l[0, 0]), float(l[1, 0]), float(l[1, 1]), *out, std)

    def _next_noise(self):
        """The next step's five deviates: floats, or five (N,) rows (views into the block, valid
        until the next call)."""
        if self._k == self.block_steps:
            self._draw_block()
            self._k = 0
        n = self._noise[self._k]
        self._k += 1
        return n

    def _draw_block(self) -> None:
        """The next block_steps x 5 deviates of each vehicle's generator, in its stream's order; for
        a batch laid out (step, 5, N), so that a step's deviates are contiguous rows, written a
        chunk of vehicles at a time (a vehicle's values scattered one by one over the block cost
        ~10x more) into the block reused from the last draw."""
        b = self.block_steps
        if not self.batch:
            self._noise = self._rngs[0].standard_normal((b, 5)).tolist()
            return
        n = len(self._rngs)
        if self._noise is None:
            self._noise = np.empty((b, 5, n))
        rows = np.empty((min(_CHUNK, n), b, 5))
        for i0 in range(0, n, _CHUNK):
            chunk = rows[:min(_CHUNK, n - i0)]
            for g, row in zip(self._rngs[i0:i0 + _CHUNK], chunk):
                g.standard_normal(out=row)
            self._noise[:, :, i0:i0 + len(chunk)] = chunk.transpose(1, 2, 0)

    def _output(self):
        xu, v1, v2, w1, w2 = self._x
        cv0, cv1 = self._v[7], self._v[8]
        cw0, cw1 = self._w[7], self._w[8]
        v = cv0 * v1 + cv1 * v2
        w = cw0 * w1 + cw1 * w2
        ex, ey = self._e
        self.turb_enu = (xu * ex - v * ey, xu * ey + v * ex, w)

    def mean_enu(self, z_m):
        """The mean wind at height z_m (float or array), m/s, ENU. A batch member equals its single
        run bit for bit: the power law through numpy's float_power, which calls the C library's
        pow as Python's float power does (numpy's power may use its own SIMD routine, which can
        differ in the last bit), the logarithm per vehicle with math.log (numpy's log may differ
        likewise); the clamps and divisions, correctly rounded either way, in numpy."""
        mx, my = self._mean
        p = self.p
        if p.profile == "uniform":
            return (mx, my, 0.0)
        if self.batch:
            if p.profile == "power":
                f = np.float_power(np.maximum(z_m, 0.0) / p.ref_alt_m, p.power_exp)
            else:
                base = np.maximum(z_m, p.roughness_m) / p.roughness_m
                f = np.fromiter(map(math.log, base.tolist()), float, len(base)) / math.log(p.ref_alt_m / p.roughness_m)
        else:
            f = profile_factor(p, z_m)
        return (mx * f, my * f, 0.0 * f)

    def update(self, t_s: float, pos_enu_m):
        """The air's velocity over the step that starts at t_s, at the position pos_enu_m, m/s ENU."""
        mx, my, mz = self.mean_enu(pos_enu_m[2])
        tx, ty, tz = self.turb_enu
        p = self.p
        if p.gust_enabled:
            g = gust_shape(p, t_s)
            return (mx + tx + g * p.gust_x_mps, my + ty + g * p.gust_y_mps, mz + tz + g * p.gust_z_mps)
        return (mx + tx, my + ty, mz + tz)

    def advance(self) -> None:
        """Move the turbulence filters on by one integration step (exact discretisation)."""
        if not self._turb:
            return
        n = self._next_noise()
        xu, v1, v2, w1, w2 = self._x
        a, b = self._u
        f11, f12, f21, f22, l11, l21, l22 = self._v[:7]
        g11, g12, g21, g22, k11, k21, k22 = self._w[:7]
        self._x = (a * xu + b * n[0],
                   f11 * v1 + f12 * v2 + l11 * n[1], f21 * v1 + f22 * v2 + l21 * n[1] + l22 * n[2],
                   g11 * w1 + g12 * w2 + k11 * n[3], g21 * w1 + g22 * w2 + k21 * n[3] + k22 * n[4])
        self._output()
