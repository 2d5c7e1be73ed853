"""Flying the scenarios through a SITL and writing what a run produces: CSV, metrics JSON, figures.

Files go into an output folder as NAME_CASE.csv, NAME_CASE_metrics.json and NAME_CASE_*.png, CASE
being no_wind or wind (README.md lists them).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import montecarlo, plots, report
from .control import missions, results, robustness
from .control.flying import Flown
from .control.flying import fly_mission_mavlink
from .control.loader import believed_params
from .flight import History, held_params, wind_force_enu
from .metrics import attitude_maxima_deg, tracking_metrics
from .openloop import scenarios
from .openloop.schedule import Schedule, fly_schedule_mavlink, fly_schedule_offline


def case_name(wind: bool) -> str:
    return "wind" if wind else "no_wind"


def save_history(stem: Path, h: History, client, mcap: bool) -> None:
    """STEM.csv of the flight, and with `mcap` STEM.mcap (gcs_scripts.mcap_export)."""
    np.savetxt(f"{stem}.csv", h.table(), delimiter=",", header=",".join(h.columns), comments="", fmt="%.9g")
    if mcap:
        from .mcap_export import write_history

        write_history(f"{stem}.mcap", h, client.target_system)


def fly(plan: Schedule, client) -> History:
    """Fly a plan through the SITL behind `client`, with a progress bar on stderr if it is a terminal."""
    label = f"{plan.name}{' wind' if plan.params.wind.enabled else ''}"
    with tqdm(total=plan.n_frames, desc=label, unit="frame", leave=False, file=sys.stderr, disable=None) as bar:
        return fly_schedule_mavlink(plan, client, progress=bar.update)


def run_scenario(name: str, wind: bool, seed: int, out: Path, client, frames: int | None = None,
                 params=None, mcap: bool = False) -> tuple[dict, History, Schedule]:
    """Fly one scenario (its first `frames` frames if given) with the commands computed for the
    vehicle `params` (the paper's by default); write its CSV (and with `mcap` its MCAP), metrics
    JSON and figures into out; return (metrics, history, plan)."""
    plan = scenarios.build(name, params, wind=wind, seed=seed)
    if frames is not None:
        plan = plan.shortened(frames)
    h = fly(plan, client)
    stem = out / f"{name}_{case_name(wind)}"
    out.mkdir(parents=True, exist_ok=True)
    save_history(stem, h, client, mcap)
    result = {"scenario": name, "wind": wind, "seed": seed, "frames": plan.n_frames, **attitude_maxima_deg(h.euler_rad)}
    if plan.reference_enu_m is not None:
        result.update(tracking_metrics(h.pos_enu_m, plan.reference_enu_m), clamped_frames=plan.clamped_frames)
    else:
        ok, text = scenarios.verdict(plan, h)
        result.update(as_predicted=bool(ok), verdict=text)
    case = f"{name}, {case_name(wind).replace('_', ' ')}"
    figs = [plots.path_3d(Path(f"{stem}_path3d.png"), case, plan.reference_enu_m, {"flown": h}),
            plots.positions(Path(f"{stem}_xyz.png"), case, plan.reference_enu_m, {"flown": h}),
            plots.attitude(Path(f"{stem}_attitude.png"), case, h),
            plots.rotor_speeds(Path(f"{stem}_rotors.png"), case, h),
            plots.voltages(Path(f"{stem}_volts.png"), case, h)]
    if wind:
        figs.append(plots.wind_force(Path(f"{stem}_wind.png"), f"{case} (seed {seed})", h.t_s,
                                     wind_force_enu(plan.params, plan.n_frames)))
    result["figures"] = [str(f) for f in figs]
    Path(f"{stem}_metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    return result, h, plan


def _errors_only(result: dict) -> dict:
    keep = ("rms_m", "max_m", "final_m", "max_roll_deg", "max_pitch_deg", "max_yaw_deg", "clamped_frames")
    return {k: result[k] for k in keep + tuple(k for k in ("max_tilt_deg", "error") if k in result)}


def _case_label(loop: str, wind: bool) -> str:
    return f"{loop}, {case_name(wind).replace('_', ' ')}"


def run_tracking_pair(name: str, seed: int, out: Path, client, frames: int | None = None, controller_cls=None,
                      mcap: bool = False) -> tuple[dict, list[Path]]:
    """Both cases of a tracking scenario open loop (and, given controller_cls, closed loop with it:
    under the key "closed_loop") and the combined figures of all the flights."""
    results, runs, plan = {}, {}, None
    for wind in (False, True):
        result, h, plan = run_scenario(name, wind, seed, out, client, frames, mcap=mcap)
        results[case_name(wind)] = _errors_only(result)
        runs[_case_label("open loop", wind)] = h
        if not wind:  # the same trajectory in float64: what the float32 telemetry cannot resolve
            exact = tracking_metrics(fly_schedule_offline(plan).pos_enu_m, plan.reference_enu_m)
            results["no_wind"].update({f"float64_{k}": v for k, v in exact.items()})
    if controller_cls is not None:
        results["closed_loop"] = {}
        for wind in (False, True):
            result, flown = run_closed_loop(name, wind, seed, out, client, controller_cls, frames=frames, mcap=mcap)
            results["closed_loop"][case_name(wind)] = _errors_only(result)
            runs[_case_label("closed loop", wind)] = flown.history
    both = f"{name}, no wind and wind (seed {seed})"
    figs = [plots.path_3d(out / f"{name}_path3d.png", both, plan.reference_enu_m, runs),
            plots.positions(out / f"{name}_xyz.png", both, plan.reference_enu_m, runs),
            plots.errors(out / f"{name}_error.png", both, plan.reference_enu_m, runs),
            plots.wind_force(out / f"{name}_wind.png", f"{name}, wind (seed {seed})",
                             runs[_case_label("open loop", True)].t_s, wind_force_enu(plan.params, plan.n_frames))]
    return results, figs


def run_montecarlo(name: str, n_seeds: int, out: Path, frames: int | None = None, controller_cls=None,
                   believed_path=None) -> tuple[dict, list[Path]]:
    """The wind case of a reference scenario over seeds 0..n_seeds-1 (its first `frames` frames if
    given), open loop or, given controller_cls (built on believed_path's parameters, default the
    vehicle's), closed loop; the paper's value ranked in each metric's distribution, a histogram."""
    if controller_cls is None:
        plan = scenarios.build(name, wind=True)
        plan = plan if frames is None else plan.shortened(frames)
        mc, loop, stem = montecarlo.run(plan, range(n_seeds)), "open loop", name
    else:
        mission = missions.build(name, wind=True)
        mission = mission if frames is None else mission.shortened(frames)
        believed = believed_params(believed_path, mission.params)
        mission.check_limits(believed)
        mc = montecarlo.run_closed_loop(mission, controller_cls(believed), range(n_seeds))
        loop, stem = "closed loop", f"{name}_closed_loop"
    summary = montecarlo.summary(mc)
    for key in ("rms_m", "max_m", "final_m"):
        summary[key]["paper_rank_pct"] = montecarlo.rank_percent(mc.metrics[key], report.PAPER[name]["wind"][key])
    title = f"{name}, wind, {loop}: RMS position error over {n_seeds} seeds (0..{n_seeds - 1})"
    if controller_cls is None:
        figs = [plots.histogram(out / f"{stem}_montecarlo_rms.png", title, mc.metrics["rms_m"],
                                report.PAPER[name]["wind"]["rms_m"], "RMS position error [m]")]
    else:  # millimetres: the paper's metres would be off the axis
        figs = [plots.histogram(out / f"{stem}_montecarlo_rms.png", title, mc.metrics["rms_m"] * 1e3, None,
                                "RMS position error [mm]")]
    return {"n_seeds": n_seeds, "summary": summary}, figs


def run_robustness(n_seeds: int, frames: int | None = None) -> dict:
    """{scenario: {case: worst metrics}} of the reference controller in every robustness case
    (gcs_scripts.control.robustness), with the paper's wind, over seeds 0..n_seeds-1."""
    out = {}
    for name in scenarios.REFERENCES:
        mission = missions.build(name, wind=True)
        mission = mission if frames is None else mission.shortened(frames)
        out[name] = {case: robustness.worst(mission, case, range(n_seeds)) for case in robustness.CASES}
    return out


def run_closed_loop(name: str, wind: bool, seed: int, out: Path, client, controller_cls, believed_path=None,
                    frames: int | None = None, mcap: bool = False) -> tuple[dict, Flown]:
    """Fly mission `name` closed loop through the SITL behind client, on the vehicle it holds (read
    back, gcs_scripts.flight.held_params), with controller_cls(believed params: the file
    believed_path, or that vehicle); write NAME_closed_loop_CASE.csv (and with `mcap` its MCAP),
    _metrics.json and the figures even when the controller fails (the metrics then say so, over the
    frames flown); return (metrics, flown)."""
    mission = missions.build(name, wind=wind, seed=seed, params=held_params(client))
    if frames is not None:
        mission = mission.shortened(frames)
    believed = believed_params(believed_path, mission.params)
    mission.check_limits(believed)
    label = f"{name} closed loop{' wind' if wind else ''}"
    with tqdm(total=mission.n_frames, desc=label, unit="frame", leave=False, file=sys.stderr, disable=None) as bar:
        flown = fly_mission_mavlink(mission, controller_cls(believed), client, progress=bar.update)
    stem = out / f"{name}_closed_loop_{case_name(wind)}"
    out.mkdir(parents=True, exist_ok=True)
    h = flown.history
    save_history(stem, h, client, mcap)
    result = {"scenario": name, "closed_loop": True, "wind": wind, "seed": seed, "frames": len(h.t_s) - 1,
              **results.flight_metrics(mission, flown), **attitude_maxima_deg(h.euler_rad), "error": flown.error}
    case = f"{name} closed loop, {case_name(wind).replace('_', ' ')}"
    ref = mission.reference_enu_m[:len(h.t_s)]
    figs = [plots.path_3d(Path(f"{stem}_path3d.png"), case, ref, {"flown": h}),
            plots.positions(Path(f"{stem}_xyz.png"), case, ref, {"flown": h}),
            plots.attitude(Path(f"{stem}_attitude.png"), case, h),
            plots.rotor_speeds(Path(f"{stem}_rotors.png"), case, h),
            plots.voltages(Path(f"{stem}_volts.png"), case, h)]
    result["figures"] = [str(f) for f in figs]
    Path(f"{stem}_metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    return result, flown
