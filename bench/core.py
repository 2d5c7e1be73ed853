"""Benchmark of the dynamics core, measured in one run (`make bench` or `python bench/core.py`).

1. Single vehicle: our Simulation.step (one RK4 frame) next to a minimal plain-float RK4 of the
   same model (quaternion, plus frame, no ground contact) written below.
2. Batch: vehicle-steps per second of our Simulation(n=N) next to a minimal bare-numpy RK4 of
   the paper's 16-state Euler-angle model on a packed (N, 16) array, written below; ours is run
   in both attitude forms, so the Euler row is the like-for-like one.
3. The models beyond the paper (docs/model.md sections 13-16): our quaternion step with all of
   them on (air velocity with a power-law profile, Dryden turbulence and the 1-cosine gust, body
   and rotor drag, the battery, ground effect) next to all of them off, single vehicle and batch,
   in alternating rounds that each span whole blocks of the turbulence's random draws.
   With them off the step is the paper's, built without them: the first two tables are unchanged.
4. What the generated code buys (vehicle/extended.py): one frame of the model's one statement
   (vehicle.model.make_derivative under vehicle.integrator.rk4_step, then the constraint) next to
   the generated substep the simulation runs, single vehicle; and what a PARAM_SET of a value
   costs (Simulation.set_params: the generated code is compiled once per structure, then reused).
The baselines inline the paper's numbers and equations on purpose: they are the yardstick.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vehicle import Params, Simulation, hover_rotor_speed_radps, hover_voltage_v  # noqa: E402

M, G, IXX, IYY, IZZ, L, B, D, JR, AM2, BM = 0.468, 9.81, 4.856e-3, 4.856e-3, 8.801e-3, 0.225, 2.98e-6, 1.14e-7, 3.36e-5, 0.005, 900.0
H = 0.01
W_H = math.sqrt(M * G / (4 * B))
V_H = AM2 * W_H * W_H / BM
VOLTS = (V_H * 1.001, V_H, V_H * 0.999, V_H)


def minimal_f(s, v):
    x, y, z, vx, vy, vz, qw, qx, qy, qz, p, q, r, w1, w2, w3, w4 = s
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    u1 = B * (s1 + s2 + s3 + s4)
    u2, u3, u4 = L * B * (s4 - s2), L * B * (s3 - s1), D * (-s1 + s2 - s3 + s4)
    wr = w1 - w2 + w3 - w4
    return (vx, vy, vz,
            2 * (qx * qz + qw * qy) * u1 / M, 2 * (qy * qz - qw * qx) * u1 / M, (1 - 2 * (qx * qx + qy * qy)) * u1 / M - G,
            -0.5 * (qx * p + qy * q + qz * r), 0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q + qz * p - qx * r), 0.5 * (qw * r + qx * q - qy * p),
            ((IYY - IZZ) * q * r - JR * q * wr + u2) / IXX, ((IZZ - IXX) * p * r + JR * p * wr + u3) / IYY,
            ((IXX - IYY) * p * q + u4) / IZZ,
            BM * v[0] - AM2 * s1, BM * v[1] - AM2 * s2, BM * v[2] - AM2 * s3, BM * v[3] - AM2 * s4)


def minimal_rk4(s, v):
    k1 = minimal_f(s, v)
    k2 = minimal_f([a + 0.5 * H * k for a, k in zip(s, k1)], v)
    k3 = minimal_f([a + 0.5 * H * k for a, k in zip(s, k2)], v)
    k4 = minimal_f([a + H * k for a, k in zip(s, k3)], v)
    s = [a + H / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4)]
    n = math.sqrt(s[6] ** 2 + s[7] ** 2 + s[8] ** 2 + s[9] ** 2)
    s[6:10] = [c / n for c in s[6:10]]
    s[13:17] = [min(max(w, 0.0), 1300.0) for w in s[13:17]]
    return s


def bare_numpy_f(s, v):
    """The paper's Euler-angle model on a packed (N, 16) array."""
    x, y, z, vx, vy, vz, ph, th, ps, p, q, r, w1, w2, w3, w4 = s.T
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    u1 = B * (s1 + s2 + s3 + s4)
    u2, u3, u4 = L * B * (s4 - s2), L * B * (s3 - s1), D * (-s1 + s2 - s3 + s4)
    wr = w1 - w2 + w3 - w4
    cph, sph, cth, sth, cps, sps = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    qr = q * sph + r * cph
    return np.stack([vx, vy, vz,
                     (cph * sth * cps + sph * sps) * u1 / M, (cph * sth * sps - sph * cps) * u1 / M, cph * cth * u1 / M - G,
                     p + qr * sth / cth, q * cph - r * sph, qr / cth,
                     ((IYY - IZZ) * q * r - JR * q * wr + u2) / IXX, ((IZZ - IXX) * p * r + JR * p * wr + u3) / IYY,
                     ((IXX - IYY) * p * q + u4) / IZZ,
                     BM * v[0] - AM2 * s1, BM * v[1] - AM2 * s2, BM * v[2] - AM2 * s3, BM * v[3] - AM2 * s4], axis=1)


def bare_numpy_rk4(s, v):
    k1 = bare_numpy_f(s, v)
    k2 = bare_numpy_f(s + 0.5 * H * k1, v)
    k3 = bare_numpy_f(s + 0.5 * H * k2, v)
    k4 = bare_numpy_f(s + H * k3, v)
    s = s + H / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.clip(s[:, 12:16], 0.0, 1300.0, out=s[:, 12:16])
    return s


def best_of(fn, repeats: int, number: int) -> float:
    """Best time per call over `repeats` rounds of `number` calls, seconds."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def paper_params(attitude: str, ground: bool = False) -> Params:
    p = Params().replace("ground", enabled=ground).replace("integration", attitude=attitude)
    return p.replace("initial", pos_enu_m=(0.0, 0.0, 1.0), rotor_radps=(hover_rotor_speed_radps(p.airframe),) * 4)


def single_vehicle() -> None:
    assert abs(V_H - hover_voltage_v(Params().airframe)) < 1e-12
    state = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] + [W_H] * 4
    sims = {name: Simulation(paper_params("quaternion", ground)) for name, ground in (("ours", False), ("ours+ground", True))}
    t_min = best_of(lambda: minimal_rk4(state, VOLTS), 7, 3000)
    print("single vehicle, one RK4 frame (h = dt = 0.01 s), best of 7 x 3000:")
    print(f"  minimal plain-float RK4          {t_min * 1e6:7.2f} us")
    for name, sim in sims.items():
        t = best_of(lambda: sim.step(VOLTS), 7, 3000)
        print(f"  {name:<12s} Simulation.step     {t * 1e6:7.2f} us   ratio to minimal {t / t_min:5.2f}x")


def batch() -> None:
    print("\nbatch, vehicle-steps per second (one frame = one RK4 step):")
    print(f"  {'N':>7s} {'bare (N,16)':>12s} {'ours euler':>12s} {'ratio':>6s} {'ours quat':>12s} {'ratio':>6s}")
    for n in (1, 100, 10_000, 100_000):
        number = max(3, min(300, 300_000 // n))
        s0 = np.tile(np.r_[0.0, 0.0, 1.0, np.zeros(9), [W_H] * 4], (n, 1))
        volts = np.array(VOLTS)
        box = [s0]

        def bare():
            box[0] = bare_numpy_rk4(box[0], volts)

        rates = [n / best_of(bare, 3, number)]
        for attitude in ("euler", "quaternion"):
            sim = Simulation(paper_params(attitude), n=n)
            rates.append(n / best_of(lambda: sim.step(VOLTS), 3, number))
        print(f"  {n:>7d} {rates[0]:>12,.0f} {rates[1]:>12,.0f} {rates[1] / rates[0]:>5.2f}x"
              f" {rates[2]:>12,.0f} {rates[2] / rates[0]:>5.2f}x")


def all_models_on(p: Params) -> Params:
    return (p.replace("air", model="air", speed_mps=5.0, dir_deg=270.0, profile="power", turb_sigma_mps=1.0,
                      gust_enabled=True)
            .replace("drag", cda_x_m2=0.02, cda_y_m2=0.02, cda_z_m2=0.04, rotor_coeff=1e-5)
            .replace("battery", enabled=True).replace("ground_effect", enabled=True))


def alternating(fns, rounds: int, number: int) -> list[float]:
    """Best time per call of each of fns, over `rounds` rounds that each time every fn for `number`
    calls in turn (a change of load falls on all of them alike), seconds."""
    best = [math.inf] * len(fns)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            best[i] = min(best[i], best_of(fn, 1, number))
    return best


def models_on_off() -> None:
    """Each round spans whole blocks of the turbulence's deviates (AirField.block_steps), so that
    it carries its share of their draws."""
    print("\nmodels beyond the paper, quaternion step: all off (the paper's) vs all on, alternating rounds:")
    off, on = paper_params("quaternion"), all_models_on(paper_params("quaternion"))
    sims = Simulation(off), Simulation(on)
    t_off, t_on = alternating([lambda: sims[0].step(VOLTS), lambda: sims[1].step(VOLTS)], 9,
                              3 * sims[1].air.block_steps)
    print(f"  single vehicle  off {t_off * 1e6:7.2f} us   on {t_on * 1e6:7.2f} us   on/off {t_on / t_off:5.2f}x")
    for n in (100, 10_000):
        batch = Simulation(off, n=n), Simulation(on, n=n)
        t_off, t_on = alternating([lambda: batch[0].step(VOLTS), lambda: batch[1].step(VOLTS)], 5,
                                  batch[1].air.block_steps)
        print(f"  batch N={n:<6d}  off {n / t_off:>12,.0f}   on {n / t_on:>12,.0f} vehicle-steps/s"
              f"   on/off time {t_on / t_off:5.2f}x")


def generation() -> None:
    """The statement and the generated substep on the same state and inputs (the air's velocity
    held, the battery off: the statement's derivative reads it at every stage), best of 7."""
    from vehicle.extended import build
    from vehicle.integrator import rk4_step
    from vehicle.model import make_constraint, make_derivative
    print("\nthe model's statement vs its generated substep, one RK4 frame, single vehicle, best of 7 x 2000:")
    cases = (("paper's, ground on", paper_params("quaternion", True), (0.0, 0.0, 0.0)),
             ("air, drag, ground effect, ground", all_models_on(paper_params("quaternion", True))
              .replace("battery", enabled=False), (0.0, -5.0, 0.0)))
    for name, p, ext in cases:
        s = Simulation(p).state
        drives = tuple(p.airframe.motor_bm_radps2_per_v * v for v in VOLTS)
        f, constrain, substep = make_derivative(p), make_constraint(p), build(p, True)[0]
        assert np.allclose(constrain(rk4_step(f, s, H, drives, ext)), substep(s, drives, ext), rtol=1e-12, atol=1e-12)
        t_plain = best_of(lambda: constrain(rk4_step(f, s, H, drives, ext)), 7, 2000)
        t_gen = best_of(lambda: substep(s, drives, ext), 7, 2000)
        print(f"  {name:<34s} statement {t_plain * 1e6:7.2f} us   generated {t_gen * 1e6:6.2f} us"
              f"   {t_plain / t_gen:4.1f}x faster")
    from wire.params import with_value
    print("\na PARAM_SET of a value (SIM_MASS), all models on: Simulation.set_params, median of 31:")
    for n in (None, 100):
        sim = Simulation(all_models_on(paper_params("quaternion")), n=n)
        times = []
        for k in range(31):
            changed = with_value(sim.params, "SIM_MASS", 0.468 + 1e-4 * (k + 1))   # each a new value
            t0 = time.perf_counter()
            sim.set_params(changed)
            times.append(time.perf_counter() - t0)
        print(f"  {'single vehicle' if n is None else f'batch N={n}':<16s} {sorted(times)[15] * 1e3:6.2f} ms")


if __name__ == "__main__":
    single_vehicle()
    batch()
    if "--models" in sys.argv or len(sys.argv) == 1:
        models_on_off()
        generation()
