"""Command line: the paper's experiments through a SITL, the Monte Carlo, the report and the demo.

    python -m gcs_scripts SCENARIO [--wind] [--seed N] [--out DIR] [--connect udp:HOST:PORT]
    python -m gcs_scripts paper [--out DIR] [--seed N] [--seeds N] [--connect udp:HOST:PORT] [--frames N]
    python -m gcs_scripts montecarlo SCENARIO [--seeds N] [--out DIR]
    python -m gcs_scripts demo [--out DIR]

SCENARIO is thrust, roll, pitch, yaw, line or circle. Without --connect a SITL is started on a
free loopback port and stopped at the end. Errors are one line on stderr and a non-zero exit.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from pathlib import Path

from . import report, runs, scenarios
from .client import LockstepClient, SitlError, SitlProcess
from .flatness import LimitError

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
        p.add_argument("--frames", type=int, help="fly only the first N frames of each scenario (quick checks)")
        if wind:
            p.add_argument("--wind", action="store_true", help="fly with the paper's wind (Table 6)")

    for name in scenarios.SCENARIOS:
        common(sub.add_parser(name, help=scenarios.DESCRIPTIONS[name]), wind=True)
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


def _print_scenario(result: dict) -> None:
    if "verdict" in result:
        print(result["verdict"])
    else:
        print(f"{result['scenario']} ({runs.case_name(result['wind']).replace('_', ' ')}): RMS {result['rms_m']:.3e} m, "
              f"max {result['max_m']:.3e} m, final {result['final_m']:.3e} m; max roll/pitch/yaw "
              f"{result['max_roll_deg']:.4f}/{result['max_pitch_deg']:.4f}/{result['max_yaw_deg']:.4f} deg")
        if result["clamped_frames"]:
            print(f"warning: {result['clamped_frames']} frames wanted a voltage outside [Vmin, Vmax] and were clamped")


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
            results[name], figures[name] = runs.run_tracking_pair(name, args.seed, out, client, args.frames)
        results["natural"], figures["natural"] = {}, []
        for name in scenarios.NATURAL:
            result, _, _ = runs.run_scenario(name, False, args.seed, out, client, args.frames)
            results["natural"][name] = {"as_predicted": result["as_predicted"], "verdict": result["verdict"]}
            figures["natural"].append(Path(result["figures"][1]))
            print(result["verdict"])
    results["montecarlo"] = {}
    for name in scenarios.REFERENCES:
        results["montecarlo"][name], figs = runs.run_montecarlo(name, args.seeds, out, args.frames)
        figures[name] += figs
    (out / "metrics.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "report.md").write_text(report.markdown(results, figures, out, args.seed))
    for name in scenarios.REFERENCES:
        print(report.error_table(name, results[name]))
    print(f"report: {out / 'report.md'}; metrics: {out / 'metrics.json'}")


def cmd_demo(args) -> None:
    with _client(None) as client:
        results, figs = runs.run_tracking_pair("line", 0, args.out, client, args.frames)
    print(report.error_table("line", results))
    print(f"plot: {figs[0]}")


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # unwind, so that a SITL we started is stopped
    args = _parser().parse_args(argv)
    try:
        if args.command == "paper":
            cmd_paper(args)
        elif args.command == "demo":
            cmd_demo(args)
        elif args.command == "montecarlo":
            mc, figs = runs.run_montecarlo(args.scenario, args.seeds, args.out)
            _print_montecarlo(args.scenario, mc)
            print(f"histogram: {figs[0]}")
        else:
            with _client(args.connect) as client:
                result, _, _ = runs.run_scenario(args.command, args.wind, args.seed, args.out, client, args.frames)
            _print_scenario(result)
            print(f"files: {args.out}/{args.command}_{runs.case_name(args.wind)}.csv, _metrics.json, *.png")
    except (SitlError, LimitError, ValueError, OSError) as e:
        print(f"gcs_scripts: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
