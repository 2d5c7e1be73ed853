"""The wind model: Gauss-Markov statistics, gust shape, seeded reproducibility."""
import math

import numpy as np
import pytest

from vehicle import Params, Wind
from vehicle.wind import WindField, gust_force_enu


def random_series(p, n_steps, rngs, h=0.01):
    w = WindField(p, h, rngs)
    out = []
    for _ in range(n_steps):
        out.append(w.random_enu)
        w.advance()
    return np.array(out)  # (steps, 3[, N])


def test_gauss_markov_std_and_autocorrelation():
    """200 independent vehicles, 6000 steps each (60 s = 86 tau): std sigma and the lag-tau
    autocorrelation e^-1, within bounds several standard errors wide."""
    p = Wind(enabled=True)
    n_veh, n_steps, lag = 200, 6000, 70  # tau / h = 70
    x = random_series(p, n_steps, [np.random.default_rng(s) for s in range(n_veh)])
    std = x.std()
    assert std == pytest.approx(p.sigma_n, rel=0.03)
    a, b = x[:-lag], x[lag:]
    rho = np.mean(a * b) / np.mean(x * x)
    assert rho == pytest.approx(math.exp(-1.0), abs=0.03)


def test_gust_shape():
    p = Params().wind
    assert gust_force_enu(p, 8.0) == pytest.approx((0.18, -0.08, 0.03))
    assert gust_force_enu(p, 5.99) == (0.0, 0.0, 0.0)
    assert gust_force_enu(p, 10.01) == (0.0, 0.0, 0.0)
    assert gust_force_enu(p, 7.0)[0] == pytest.approx(0.18 * math.sin(math.pi / 4) ** 2)
    off = Wind(gust_enabled=False)
    assert gust_force_enu(off, 8.0) == (0.0, 0.0, 0.0)


def test_switches():
    rng = np.random.default_rng(0)
    assert WindField(Wind(enabled=False), 0.01, rng).force_enu(8.0) == (0.0, 0.0, 0.0)
    gust_only = WindField(Wind(enabled=True, random_enabled=False), 0.01, rng)
    assert gust_only.force_enu(8.0) == pytest.approx((0.18, -0.08, 0.03))
    random_only = WindField(Wind(enabled=True, gust_enabled=False), 0.01, rng)
    assert random_only.force_enu(8.0) == random_only.random_enu


def test_same_seed_same_sequence_other_seed_different():
    p = Wind(enabled=True)
    a = random_series(p, 3000, np.random.default_rng(42))
    b = random_series(p, 3000, np.random.default_rng(42))
    c = random_series(p, 3000, np.random.default_rng(43))
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    batch = random_series(p, 3000, [np.random.default_rng(43), np.random.default_rng(42)])
    assert np.array_equal(batch[..., 1], a) and np.array_equal(batch[..., 0], c)
