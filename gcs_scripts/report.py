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


def error_table(name: str, ours: dict) -> str:
    """Markdown rows: RMS / max / final error, ours next to the paper's, for both cases."""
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


def montecarlo_table(name: str, summary: dict, n_seeds: int) -> str:
    lines = [f"| {name}, wind, {n_seeds} seeds | mean | std | p5 | p50 | p95 | paper | paper's rank |",
             "|---|---|---|---|---|---|---|---|"]
    for key in ("rms_m", "max_m", "final_m"):
        s = summary[key]
        lines.append(f"| {key} | {s['mean']:.3f} | {s['std']:.3f} | {s['p5']:.3f} | {s['p50']:.3f} | {s['p95']:.3f} "
                     f"| {PAPER[name]['wind'][key]:.3f} | {s['paper_rank_pct']:.0f} % |")
    return "\n".join(lines)


def markdown(results: dict, figures: dict[str, list[Path]], out_dir: Path, seed: int) -> str:
    """The report: Tables 7 and 8 and the attitude maxima next to the paper's, the natural
    responses' verdicts, the Monte Carlo bands and the figures inline (paths relative to out_dir)."""
    parts = ["# The paper's experiments, reproduced through the SITL",
             "",
             f"Open-loop flatness feedforward, flown in lock step over MAVLink; wind seed {seed}. "
             "Errors e(t) = |p_ref(t) - p(t)| at every frame (10 ms). Paper: Tables 7 and 8 and section 4.",
             ""]
    for name in ("line", "circle"):
        r = results[name]
        parts += [f"## {name.capitalize()} (paper Table {TABLE_NUMBER[name]})", "",
                  error_table(name, r), "",
                  f"Without wind the SITL's positions arrive as float32 (LOCAL_POSITION_NED), which bounds "
                  f"what the MAVLink figures can resolve; the same trajectory in float64 (flown offline, "
                  f"identical to the SITL's) has RMS {_m(r['no_wind']['float64_rms_m'])} m, max "
                  f"{_m(r['no_wind']['float64_max_m'])} m, final {_m(r['no_wind']['float64_final_m'])} m.", "",
                  attitude_table(name, r), "",
                  "The wind is a force on the centre of mass: it moves the vehicle but exerts no torque, so "
                  "the attitude is the same with and without it.", ""]
        if "montecarlo" in results and name in results["montecarlo"]:
            mc = results["montecarlo"][name]
            parts += ["Wind over many seeds (vectorised core, bypassing MAVLink):", "",
                      montecarlo_table(name, mc["summary"], mc["n_seeds"]), ""]
        parts += [f"![{f.stem}]({f.relative_to(out_dir)})" for f in figures.get(name, [])] + [""]
    if "natural" in results:
        parts += ["## Natural responses from hover", ""]
        parts += [f"- {v['verdict']}" for v in results["natural"].values()] + [""]
        parts += [f"![{f.stem}]({f.relative_to(out_dir)})" for f in figures.get("natural", [])] + [""]
    return "\n".join(parts)
