"""Dryden turbulence against its PSDs and intensities (docs/model.md section 13)."""
import math

import numpy as np
import pytest

from vehicle import Params, Simulation, frames
from vehicle.air import AirField, dryden_psd, dryden_scales, second_order_discrete

H = 0.1          # coarse step: the discretisation is exact at any step
N = 64           # a batch of independent seeds
SEG = 8192       # Welch segment, 819.2 s
STEPS = 4 * SEG


def _air(**changes):
    base = dict(model="air", speed_mps=10.0, dir_deg=30.0, turb_sigma_mps=1.5, turb_alt_m=30.0)
    base.update(changes)
    return Params().replace("air", **base).air


@pytest.fixture(scope="module")
def record():
    """(STEPS, 3, N) turbulence in the wind's axes u (along), v (left of it), w (up)."""
    p = _air()
    field = AirField(p, H, [np.random.default_rng(s) for s in range(N)])
    ex, ey, _ = frames.wind_from_bearing_to_enu(1.0, p.dir_deg)     # unit vector the wind blows along, ENU
    out = np.empty((STEPS, 3, N))
    for k in range(STEPS):
        tx, ty, tz = field.turb_enu
        out[k, 0] = tx * ex + ty * ey
        out[k, 1] = -tx * ey + ty * ex
        out[k, 2] = tz
        field.advance()
    return p, out


def _welch(x):
    """One-sided PSD per Hz, Hann window, 50 % overlap, averaged over segments and the batch."""
    win = np.hanning(SEG)
    scale = 1.0 / (np.sum(win ** 2) / H)
    starts = range(0, len(x) - SEG + 1, SEG // 2)
    psd = np.zeros(SEG // 2 + 1)
    for s in starts:
        seg = x[s:s + SEG] - x[s:s + SEG].mean(axis=0)
        spec = np.abs(np.fft.rfft(seg * win[:, None], axis=0)) ** 2
        psd += spec.mean(axis=1) * scale
    psd /= len(starts)
    psd[1:-1] *= 2.0
    return np.fft.rfftfreq(SEG, H), psd


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_welch_spectra_match_the_dryden_psds_within_10_percent(record, axis):
    p, out = record
    sigmas, lengths, v = dryden_scales(p)
    f, psd = _welch(out[:, axis, :])
    fs = 1.0 / H
    images = np.arange(-200, 201)[:, None]
    # the sampled process's PSD per Hz: the continuous one (2 pi Phi(2 pi f)) aliased about fs
    oracle = sum(2 * math.pi * dryden_psd(sigmas[axis], lengths[axis], v, 2 * math.pi * np.abs(f + k * fs),
                                          "u" if axis == 0 else "v") for k in images.ravel())
    band = (f >= 4 / (SEG * H)) & (f <= 0.2 * fs)
    edges = np.geomspace(f[band][0], f[band][-1], 25)
    worst = 0.0
    for lo, hi in zip(edges, edges[1:]):
        sel = band & (f >= lo) & (f < hi)
        if sel.sum():
            worst = max(worst, abs(psd[sel].mean() / oracle[sel].mean() - 1.0))
    assert worst < 0.10


def test_variances_are_the_intensities(record):
    p, out = record
    sigmas, _, _ = dryden_scales(p)
    assert sigmas[0] == pytest.approx(1.5 / (0.177 + 0.000823 * 30 / 0.3048) ** 0.4)
    for axis in range(3):
        assert out[:, axis, :].var() == pytest.approx(sigmas[axis] ** 2, rel=0.05)


def test_second_order_discretisation_keeps_the_stationary_covariance():
    """P = Phi P Phi^T + Q for the exact step (stationarity at every step size)."""
    for t_s, h in ((3.0, 0.01), (3.0, 0.5), (15.3, 0.1)):
        phi, l, std, out = second_order_discrete(t_s, 1.0, h)
        p = np.diag(np.square(std))
        assert np.allclose(phi @ p @ phi.T + l @ l.T, p, rtol=1e-10, atol=1e-14)
        assert (np.array(out) @ p @ np.array(out)) == pytest.approx(1.0, rel=1e-12)   # variance sigma^2


def test_a_batch_member_equals_its_single_run_bit_for_bit():
    p = (Params().replace("ground", enabled=False).replace("initial", pos_enu_m=(0.0, 0.0, 10.0))
         .replace("air", model="air", speed_mps=4.0, turb_sigma_mps=1.0, profile="power", gust_enabled=True)
         .replace("drag", cda_x_m2=0.02, cda_y_m2=0.02, cda_z_m2=0.04, rotor_coeff=1e-5)
         .replace("battery", enabled=True).replace("ground_effect", enabled=True))
    batch = Simulation(p, n=3, seeds=[5, 6, 7])
    single = Simulation(p.replace("wind", seed=6))
    for _ in range(300):
        batch.step((2.2,) * 4)
        single.step((2.2,) * 4)
    assert [float(c[1]) for c in batch.state] == list(single.state)
    assert single.pos_enu_m != Simulation(p).pos_enu_m


def test_a_batch_drawing_smaller_wind_blocks_equals_its_single_runs():
    """A large batch draws the paper's random wind in blocks of fewer steps than one vehicle does
    (vehicle.wind.BLOCK_VALUES in all): each member still gets its generator's stream in order,
    across the blocks' ends."""
    p = Params().replace("ground", enabled=False).replace("wind", enabled=True, sigma_n=0.5)
    batch = Simulation(p, n=1500)
    assert batch.wind.block_steps == 16
    singles = _batch_and_singles_stepped(batch, p, (0, 777, 1499))
    assert all(sim.wind.block_steps == 1024 for sim in singles.values())


def test_a_batch_drawing_smaller_blocks_in_chunks_equals_its_single_runs(monkeypatch):
    """A large batch draws its deviates in blocks of fewer steps than one vehicle does, a chunk of
    vehicles at a time: each member still gets its generator's stream in order."""
    import vehicle.air
    monkeypatch.setattr(vehicle.air, "BLOCK_VALUES", 5 * 70 * 17)     # 70 vehicles: blocks of 17 steps
    p = (Params().replace("ground", enabled=False).replace("initial", pos_enu_m=(0.0, 0.0, 10.0))
         .replace("air", model="air", speed_mps=4.0, turb_sigma_mps=1.0))
    batch = Simulation(p, n=70)
    assert batch.air.block_steps == 17
    singles = _batch_and_singles_stepped(batch, p, (0, 63, 64, 69))
    assert all(sim.air.block_steps == 1024 for sim in singles.values())


def _batch_and_singles_stepped(batch, p, members, steps: int = 40):
    """`batch` (of parameters p, seeds p.wind.seed + i) and single runs of its `members` stepped
    alike; each single's state asserted equal to its member's, bit for bit. The singles, by member."""
    singles = {i: Simulation(p.replace("wind", seed=p.wind.seed + i)) for i in members}
    for _ in range(steps):
        batch.step((2.2,) * 4)
        for sim in singles.values():
            sim.step((2.2,) * 4)
    for i, sim in singles.items():
        assert [float(c[i]) for c in batch.state] == list(sim.state), f"member {i}"
    return singles
