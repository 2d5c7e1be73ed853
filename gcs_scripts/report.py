"""The paper's figures next to ours: tables for the terminal and the Markdown report.

PAPER holds the numbers of the paper's Tables 7 and 8 and its maximum attitude angles (section 4).
"""
from __future__ import annotations

from pathlib import Path

PAPER = {
    "line": {"no_wind": {"rms_m": 0.3041, "max_m": 0.8169, "final_m": 0.8169},
             "wind": {"rms_m": 2.1879, "max_m": 5.8096, "final_m": 5.8096},
             "attitude": {"max_roll_deg": 0.0, "max_pitch_deg": 0.7122, "max_yaw_deg": 0.0}},
    "circle": {"no_wind": {"rms_m": 0.1591, "max_m": 0.4162, "final_m": 0.4162},
               "wind": {"rms_m": 2.8950, "max_m": 7.1459, "final_m": 7.1459},
               "attitude": {"max_roll_deg": 0.7358, "max_pitch_deg": 0.7448, "max_yaw_deg": 0.0285}},
}
TABLE_NUMBER = {"line": 7, "circle": 8}
CASES = ("no_wind", "wind")


def _m(x: float) -> str:
    """A length in m, readable from nanometres to metres."""
    return f"{x:.4f}" if abs(x) >= 1e-3 else f"{x:.2e}"


METRICS = (("rms_m", "RMS"), ("max_m", "max"), ("final_m", "final"))


def error_table(name: str, ours: dict, closed: dict | None = None) -> str:
    """Markdown rows: RMS / max / final error for both cases, ours (open loop) next to the paper's;
    given `closed` ({case: metrics} of the closed loop), one row per case and metric with three
    columns: the paper (open loop), ours open loop, ours closed loop."""
    if closed is not None:
        lines = [f"| {name} (paper Table {TABLE_NUMBER[name]}) | paper, open loop | ours, open loop | "
                 "ours, closed loop |", "|---|---|---|---|"]
        for case in CASES:
            lines += [f"| {case.replace('_', ' ')}: {label} [m] | {PAPER[name][case][k]:.4f} | {_m(ours[case][k])} "
                      f"| {_m(closed[case][k])} |" for k, label in METRICS]
        return "\n".join(lines)
    lines = [f"| {name} | RMS [m] ours | paper | max [m] ours | paper | final [m] ours | paper |",
             "|---|---|---|---|---|---|---|"]
    for case in CASES:
        o, p = ours[case], PAPER[name][case]
        lines.append(f"| {case.replace('_', ' ')} | " + " | ".join(
            f"{_m(o[k])} | {p[k]:.4f}" for k in ("rms_m", "max_m", "final_m")) + " |")
    return "\n".join(lines)


def attitude_table(name: str, ours: dict) -> str:
    lines = [f"| {name} | max roll [deg] ours | paper | max pitch ours | paper | max yaw ours | paper |",
             "|---|---|---|---|---|---|---|"]
    for case in CASES:
        o, p = ours[case], PAPER[name]["attitude"]
        lines.append(f"| {case.replace('_', ' ')} | " + " | ".join(
            f"{o[k]:.4f} | {p[k]:.4f}" for k in ("max_roll_deg", "max_pitch_deg", "max_yaw_deg")) + " |")
    return "\n".join(lines)


def _v(x: float) -> str:
    """A Monte Carlo figure: 3 decimals, or 3 significant digits below 0.01."""
    return f"{x:.3f}" if abs(x) >= 0.01 or x == 0 else f"{x:.2e}"


def montecarlo_table(name: str, summary: dict, n_seeds: int, loop: str = "open loop") -> str:
    lines = [f"| {name}, wind, {loop}, {n_seeds} seeds | mean | std | p5 | p50 | p95 | paper | paper's rank |",
             "|---|---|---|---|---|---|---|---|"]
    for key in ("rms_m", "max_m", "final_m"):
        s = summary[key]
        lines.append(f"| {key} | " + " | ".join(_v(s[k]) for k in ("mean", "std", "p5", "p50", "p95"))
                     + f" | {PAPER[name]['wind'][key]:.3f} | {s['paper_rank_pct']:.0f} % |")
    return "\n".join(lines)


def robustness_table(worst: dict, n_seeds: int) -> str:
    """Markdown rows: per robustness case (gcs_scripts.control.robustness), the worst seed's errors
    in mm of each scenario, the largest tilt and the clamped frames; worst = {scenario: {case: metrics}}."""
    names = tuple(worst)
    lines = [f"| case (wind, worst of seeds 0..{n_seeds - 1}) | "
             + " | ".join(f"{n} {label} [mm]" for n in names for _, label in METRICS)
             + f" | max tilt [deg], {' / '.join(names)} | clamped frames, {' / '.join(names)} |",
             "|---|" + "---|" * (len(names) * len(METRICS) + 2)]
    for case in worst[names[0]]:
        rows = [worst[n][case] for n in names]
        lines.append(f"| {case} | " + " | ".join(f"{r[k] * 1e3:.2f}" for r in rows for k, _ in METRICS)
                     + " | " + " / ".join(f"{r['max_tilt_deg']:.1f}" for r in rows)
                     + " | " + " / ".join(f"{r['clamped_frames']:.0f}" for r in rows) + " |")
    return "\n".join(lines)


def markdown(results: dict, figures: dict[str, list[Path]], out_dir: Path, seed: int) -> str:
    """The report: Tables 7 and 8 (the paper, ours open loop and, if flown, ours closed loop) and
    the attitude maxima next to the paper's, the Monte Carlo bands of both, the robustness table,
    the natural responses' verdicts and the figures inline (paths relative to out_dir)."""
    closed = "closed_loop" in results["line"]
    parts = ["# The paper's experiments, reproduced through the SITL",
             "",
             f"Open-loop flatness feedforward{' and, closed loop, the reference controller (docs/control.md)' * closed}, "
             f"flown in lock step over MAVLink; wind seed {seed}. "
             "Errors e(t) = |p_ref(t) - p(t)| at every frame (10 ms). Paper: Tables 7 and 8 and section 4.",
             ""]
    for name in ("line", "circle"):
        r = results[name]
        parts += [f"## {name.capitalize()} (paper Table {TABLE_NUMBER[name]})", "",
                  error_table(name, r, r.get("closed_loop")), "",
                  f"Without wind the SITL's positions arrive as float32 (LOCAL_POSITION_NED), which bounds "
                  f"what the MAVLink figures can resolve; the same trajectory in float64 (flown offline, "
                  f"identical to the SITL's) has RMS {_m(r['no_wind']['float64_rms_m'])} m, max "
                  f"{_m(r['no_wind']['float64_max_m'])} m, final {_m(r['no_wind']['float64_final_m'])} m "
                  f"(open loop).", "",
                  attitude_table(name, r), "",
                  "The wind is a force on the centre of mass: it moves the vehicle but exerts no torque, so "
                  "the open-loop attitude is the same with and without it.", ""]
        if closed:
            c = r["closed_loop"]
            parts += [f"Closed loop the largest tilt is {c['no_wind']['max_tilt_deg']:.2f} deg without wind and "
                      f"{c['wind']['max_tilt_deg']:.2f} deg with it; clamped frames after the spin-up: "
                      f"{c['no_wind']['clamped_frames']} and {c['wind']['clamped_frames']}.", ""]
        mc = results.get("montecarlo", {}).get(name)
        if mc:
            parts += ["Wind over many seeds (vectorised core, bypassing MAVLink; closed loop with the state "
                      "as float32, as on the wire):", "",
                      montecarlo_table(name, mc["summary"], mc["n_seeds"]), ""]
            if "closed_loop" in mc:
                parts += [montecarlo_table(name, mc["closed_loop"]["summary"], mc["closed_loop"]["n_seeds"],
                                           "closed loop"), ""]
        parts += [f"![{f.stem}]({f.relative_to(out_dir)})" for f in figures.get(name, [])] + [""]
    if "robustness" in results:
        rob = results["robustness"]
        parts += ["## Robustness of the closed loop", "",
                  "The reference controller with its model off the vehicle's (\"model +\": mass +10 %, inertia "
                  "-10 %, b -5 %, d +10 %, Bm +5 %, Am2 -5 %; \"model -\": the opposite signs), acting on the "
                  "state one frame older (predicting the rotor speeds from its own last voltages), and on the "
                  "state as float32 as on the wire; vectorised core, paper's wind.", "",
                  robustness_table(rob["worst"], rob["n_seeds"]), ""]
    if "natural" in results:
        parts += ["## Natural responses from hover", ""]
        parts += [f"- {v['verdict']}" for v in results["natural"].values()] + [""]
        parts += [f"![{f.stem}]({f.relative_to(out_dir)})" for f in figures.get("natural", [])] + [""]
    return "\n".join(parts)
