"""The wind case over many seeds at once, on the vectorised core (vehicle.Simulation with n = N).

This path bypasses MAVLink and the SITL: it flies the same plan (the same float32 controls turned
into the same float64 voltages by wire.controls, the same float32-rounded initial state) on a
batch whose member i has wind seed seeds[i], so each member's trajectory is, bit for bit, the one
the SITL flies with WIND_SEED = seeds[i] (tests/test_gcs_sitl.py checks it). The paper
reports one wind realisation; this gives the distribution its figures come from.

`run_closed_loop` does the same for a controller (gcs_scripts.control): one controller object over
the batch, handed the state as float32 as it arrives over MAVLink, so that member i flies what the
SITL flies with that seed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle import Simulation, frames

from .control import ControllerError, flying, results
from .control.missions import Mission
from .openloop.schedule import Schedule
from .metrics import position_error_m

PERCENTILES = (5, 25, 50, 75, 95)


@dataclass(frozen=True)
class MonteCarlo:
    seeds: np.ndarray                    # (N,)
    metrics: dict[str, np.ndarray]       # (N,) each: rms_m, max_m, final_m and max_roll_deg, max_pitch_deg,
                                         # max_yaw_deg (open loop) or gcs_scripts.control.results' (closed loop)
    error_m: np.ndarray                  # (K + 1, N) e(t_k) of each seed


def run(plan: Schedule, seeds) -> MonteCarlo:
    """Fly `plan` (wind enabled in plan.params) once per seed in one batch."""
    seeds = np.asarray(seeds, dtype=np.int64)
    if seeds.size == 0:
        raise ValueError("a Monte Carlo needs at least one seed")
    sim = Simulation(plan.params, n=len(seeds), seeds=[int(s) for s in seeds])
    ref = plan.reference_enu_m
    error = np.empty((plan.n_frames + 1, len(seeds)))
    peak_rad = np.zeros((3, len(seeds)))
    for k, volts in enumerate(plan.volts_v()):
        error[k] = position_error_m(np.stack(sim.pos_enu_m, axis=-1), ref[k])
        np.maximum(peak_rad, np.abs(frames.quat_to_euler(sim.quat_wxyz_enu_flu)), out=peak_rad)
        sim.step(tuple(float(v) for v in volts))
    error[-1] = position_error_m(np.stack(sim.pos_enu_m, axis=-1), ref[-1])
    np.maximum(peak_rad, np.abs(frames.quat_to_euler(sim.quat_wxyz_enu_flu)), out=peak_rad)
    peak_deg = np.degrees(peak_rad)
    metrics = {"rms_m": np.sqrt(np.mean(error * error, axis=0)), "max_m": error.max(axis=0), "final_m": error[-1],
               "max_roll_deg": peak_deg[0], "max_pitch_deg": peak_deg[1], "max_yaw_deg": peak_deg[2]}
    return MonteCarlo(seeds, metrics, error)


def run_closed_loop(mission: Mission, controller, seeds) -> MonteCarlo:
    """Fly `mission` (wind enabled in mission.params) closed loop with `controller`, once per seed
    in one batch."""
    seeds = np.asarray(seeds, dtype=np.int64)
    if seeds.size == 0:
        raise ValueError("a Monte Carlo needs at least one seed")
    flown = flying.fly_mission_offline(mission, controller, seeds=seeds, wire_state=True)
    if flown.error:
        raise ControllerError(flown.error)
    error = position_error_m(np.moveaxis(flown.pos_enu_m, -1, 1), mission.reference_enu_m[:, None, :])
    return MonteCarlo(seeds, results.flight_metrics(mission, flown), error)


def summary(mc: MonteCarlo) -> dict[str, dict[str, float]]:
    """{metric: {"mean", "std", "p5", "p25", "p50", "p75", "p95"}}."""
    out = {}
    for name, values in mc.metrics.items():
        row = {"mean": float(np.mean(values)), "std": float(np.std(values))}
        row.update({f"p{q}": float(v) for q, v in zip(PERCENTILES, np.percentile(values, PERCENTILES))})
        out[name] = row
    return out


def rank_percent(values, x: float) -> float:
    """Percentage of `values` below x: where a single realisation (the paper's) falls."""
    return float(100.0 * np.mean(np.asarray(values) < x))
