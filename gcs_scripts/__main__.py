"""Command line: the paper's experiments through a SITL, the Monte Carlo, the report and the demo.

    python -m gcs_scripts SCENARIO [--wind] [--seed N] [--out DIR] [--connect udp:HOST:PORT]
    python -m gcs_scripts paper [--out DIR] [--seed N] [--seeds N] [--connect udp:HOST:PORT]
    python -m gcs_scripts montecarlo SCENARIO [--seeds N] [--out DIR]
    python -m gcs_scripts demo [--out DIR]

SCENARIO is thrust, roll, pitch, yaw, line or circle. Without --connect a SITL is started on a
free loopback port and stopped at the end. Errors are one line on stderr and a non-zero exit.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import montecarlo, plots, report, scenarios
from .client import LockstepClient, SitlError, SitlProcess
from .flatness import LimitError
from .flight import History, Plan, fly_mavlink, fly_offline, wind_force_enu
from .metrics import attitude_maxima_deg, tracking_metrics

DEFAULT_OUT = Path("out")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        self.exit(2, f"gcs_scripts: error: {message} (see python -m gcs_scripts --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m gcs_scripts", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                help=f"one of {', '.join(scenarios.SCENARIOS)}, paper, montecarlo, demo")

    def common(p, wind: bool):
        p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default out/)")
        p.add_argument("--seed", type=int, default=0, help="wind seed (default 0)")
        p.add_argument("--connect", metavar="udp:HOST:PORT", help="use a running SITL instead of starting one")
        if wind:
            p.add_argument("--wind", action="store_true", help="fly with the paper's wind (Table 6)")
            p.add_argument("--frames", type=int, help="fly only the first N frames (quick checks)")

    for name in scenarios.SCENARIOS:
        common(sub.add_parser(name, help=f"the {name} scenario"), wind=True)
    paper = sub.add_parser("paper", help="every scenario and the Markdown report")
    common(paper, wind=False)
    paper.add_argument("--seeds", type=int, default=1000, help="Monte Carlo seeds for the report (default 1000)")
    mc = sub.add_parser("montecarlo", help="the wind case over many seeds, on the vectorised core (no MAVLink)")
    mc.add_argument("scenario", choices=tuple(scenarios.REFERENCES))
    mc.add_argument("--seeds", type=int, default=1000)
    mc.add_argument("--out", type=Path, default=DEFAULT_OUT)
    demo = sub.add_parser("demo", help="the line with and without wind through a SITL started here")
    demo.add_argument("--out", type=Path, default=DEFAULT_OUT / "demo")
    demo.add_argument("--frames", type=int, help="fly only the first N frames (quick checks)")
    return parser


@contextlib.contextmanager
def _client(connect: str | None):
    """A connected LockstepClient: to --connect's SITL, or to one started here and stopped after."""
    with contextlib.ExitStack() as stack:
        address = connect or stack.enter_context(SitlProcess()).address
        client = stack.enter_context(LockstepClient(address, timeout_s=0.5, retries=6))
        client.connect()
        yield client


def fly(plan: Plan, client) -> History:
    label = f"{plan.name}{' wind' if plan.params.wind.enabled else ''}"
    with tqdm(total=plan.n_frames, desc=label, unit="frame", leave=False, file=sys.stderr) as bar:
        return fly_mavlink(plan, client, progress=bar.update)


def _case(wind: bool) -> str:
    return "wind" if wind else "no_wind"


def run_scenario(name: str, wind: bool, seed: int, out: Path, client, frames: int | None = None
                 ) -> tuple[dict, History, Plan]:
    """Fly one scenario (its first `frames` frames if given); write its CSV, metrics JSON and
    figures into out; return (metrics, history, plan)."""
    plan = scenarios.build(name, wind=wind, seed=seed)
    if frames is not None:
        plan = plan.shortened(frames)
    h = fly(plan, client)
    stem = out / f"{name}_{_case(wind)}"
    out.mkdir(parents=True, exist_ok=True)
    np.savetxt(f"{stem}.csv", h.table(), delimiter=",", header=",".join(History.COLUMNS), comments="", fmt="%.9g")
    result = {"scenario": name, "wind": wind, "seed": seed, "frames": plan.n_frames, **attitude_maxima_deg(h.euler_rad)}
    if plan.reference_enu_m is not None:
        result.update(tracking_metrics(h.pos_enu_m, plan.reference_enu_m), clamped_frames=plan.clamped_frames)
    else:
        ok, text = scenarios.verdict(plan, h)
        result.update(as_predicted=bool(ok), verdict=text)
    title = f"{name}, {_case(wind).replace('_', ' ')}"
    figs = [plots.path_3d(Path(f"{stem}_path3d.png"), title, plan.reference_enu_m, {title: h}),
            plots.positions(Path(f"{stem}_xyz.png"), title, plan.reference_enu_m, {title: h}),
            plots.attitude(Path(f"{stem}_attitude.png"), title, h),
            plots.rotor_speeds(Path(f"{stem}_rotors.png"), title, h),
            plots.voltages(Path(f"{stem}_volts.png"), title, h)]
    if wind:
        figs.append(plots.wind_force(Path(f"{stem}_wind.png"), f"wind force, seed {seed}", h.t_s,
                                     wind_force_enu(plan.params, plan.n_frames)))
    result["figures"] = [str(f) for f in figs]
    Path(f"{stem}_metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    return result, h, plan


def _print_scenario(result: dict) -> None:
    if "verdict" in result:
        print(result["verdict"])
    else:
        print(f"{result['scenario']} ({_case(result['wind']).replace('_', ' ')}): RMS {result['rms_m']:.3e} m, "
              f"max {result['max_m']:.3e} m, final {result['final_m']:.3e} m; max roll/pitch/yaw "
              f"{result['max_roll_deg']:.4f}/{result['max_pitch_deg']:.4f}/{result['max_yaw_deg']:.4f} deg")
        if result["clamped_frames"]:
            print(f"warning: {result['clamped_frames']} frames wanted a voltage outside [Vmin, Vmax] and were clamped")


def _errors_only(result: dict) -> dict:
    keep = ("rms_m", "max_m", "final_m", "max_roll_deg", "max_pitch_deg", "max_yaw_deg", "clamped_frames")
    return {k: result[k] for k in keep}


def run_tracking_pair(name: str, seed: int, out: Path, client, frames: int | None = None
                      ) -> tuple[dict, list[Path]]:
    """Both cases of a tracking scenario and the paper-style combined figures."""
    results, runs, plan = {}, {}, None
    for wind in (False, True):
        result, h, plan = run_scenario(name, wind, seed, out, client, frames)
        results[_case(wind)] = _errors_only(result)
        runs[_case(wind).replace("_", " ")] = h
        if not wind:  # the same trajectory in float64: what the float32 telemetry cannot resolve
            exact = tracking_metrics(fly_offline(plan).pos_enu_m, plan.reference_enu_m)
            results["no_wind"].update({f"float64_{k}": v for k, v in exact.items()})
    figs = [plots.path_3d(out / f"{name}_path3d.png", f"{name}: reference and flown paths", plan.reference_enu_m, runs),
            plots.positions(out / f"{name}_xyz.png", f"{name}: position against time", plan.reference_enu_m, runs),
            plots.wind_force(out / f"{name}_wind.png", f"{name}: wind force, seed {seed}", runs["wind"].t_s,
                             wind_force_enu(plan.params, plan.n_frames))]
    return results, figs


def run_montecarlo(name: str, n_seeds: int, out: Path) -> tuple[dict, list[Path]]:
    plan = scenarios.build(name, wind=True)
    mc = montecarlo.run(plan, range(n_seeds))
    summary = montecarlo.summary(mc)
    for key in ("rms_m", "max_m", "final_m"):
        summary[key]["paper_rank_pct"] = montecarlo.rank_percent(mc.metrics[key], report.PAPER[name]["wind"][key])
    figs = [plots.histogram(out / f"{name}_montecarlo_rms.png", f"{name}, wind: RMS error over {n_seeds} seeds",
                            mc.metrics["rms_m"], report.PAPER[name]["wind"]["rms_m"], "RMS error [m]")]
    return {"n_seeds": n_seeds, "summary": summary}, figs


def _print_montecarlo(name: str, mc: dict) -> None:
    print(f"{name}, wind, {mc['n_seeds']} seeds (vectorised core, bypassing MAVLink):")
    print(f"  {'metric':<14}{'mean':>9}{'std':>9}{'p5':>9}{'p25':>9}{'p50':>9}{'p75':>9}{'p95':>9}")
    for key, s in mc["summary"].items():
        print(f"  {key:<14}" + "".join(f"{s[k]:9.4f}" for k in ("mean", "std", "p5", "p25", "p50", "p75", "p95")))
    for key in ("rms_m", "max_m", "final_m"):
        s = mc["summary"][key]
        print(f"  paper's {key} {report.PAPER[name]['wind'][key]:.4f} lies above {s['paper_rank_pct']:.0f} % of the seeds")


def cmd_paper(args) -> None:
    out, results, figures = args.out, {}, {}
    with _client(args.connect) as client:
        for name in scenarios.REFERENCES:
            results[name], figures[name] = run_tracking_pair(name, args.seed, out, client)
        results["natural"], figures["natural"] = {}, []
        for name in scenarios.NATURAL:
            result, _, _ = run_scenario(name, False, args.seed, out, client)
            results["natural"][name] = {"as_predicted": result["as_predicted"], "verdict": result["verdict"]}
            figures["natural"].append(Path(result["figures"][1]))
            print(result["verdict"])
    results["montecarlo"] = {}
    for name in scenarios.REFERENCES:
        results["montecarlo"][name], figs = run_montecarlo(name, args.seeds, out)
        figures[name] += figs
    (out / "metrics.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "report.md").write_text(report.markdown(results, figures, out, args.seed))
    for name in scenarios.REFERENCES:
        print(report.error_table(name, results[name]))
    print(f"report: {out / 'report.md'}; metrics: {out / 'metrics.json'}")


def cmd_demo(args) -> None:
    with _client(None) as client:
        results, figs = run_tracking_pair("line", 0, args.out, client, args.frames)
    print(report.error_table("line", results))
    print(f"plot: {figs[0]}")


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "paper":
            cmd_paper(args)
        elif args.command == "demo":
            cmd_demo(args)
        elif args.command == "montecarlo":
            mc, figs = run_montecarlo(args.scenario, args.seeds, args.out)
            _print_montecarlo(args.scenario, mc)
            print(f"histogram: {figs[0]}")
        else:
            with _client(args.connect) as client:
                result, _, _ = run_scenario(args.command, args.wind, args.seed, args.out, client, args.frames)
            _print_scenario(result)
            print(f"files: {args.out}/{args.command}_{_case(args.wind)}.csv, _metrics.json, *.png")
    except (SitlError, LimitError, ValueError, OSError) as e:
        print(f"gcs_scripts: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
