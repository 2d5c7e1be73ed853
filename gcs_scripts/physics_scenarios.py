"""Scenarios of the models beyond the paper (docs/model.md sections 13-16), with figures.

    python -m gcs_scripts.physics_scenarios hover [--wind-model force|air] [--turbulence none|light|moderate|severe]
                                                  [--wind-speed M/S] [--seconds S] [--seed N] [--out DIR]
    python -m gcs_scripts.physics_scenarios endurance [--capacity MAH] [--out DIR]
    python -m gcs_scripts.physics_scenarios physics [--turbulence LEVEL] [--wind-speed M/S] [--seed N] [--out DIR]

hover: the paper's quadrotor at 10 m, open loop at the hover voltage, through a SITL of its own:
once with the paper's ideal model (no wind), once with the chosen wind (air: mean wind from the
west, Dryden turbulence at the MIL-F-8785C level, body drag C_d A 0.02/0.02/0.04 m^2); the table
says how far each drifts. endurance: a battery hover (vehicle.Simulation, no SITL: 1e5 frames)
whose duty cycle is corrected for the measured pack voltage each frame (c = V_h / V_term, as a
voltage-compensating ESC does), until the terminal voltage reaches the cutoff; the flight time
next to the estimate capacity / hover current at full charge. physics: the report of what each
effect changes next to the paper's ideal model (docs/model.md section 17): the closed-loop line and
circle (the reference controller, gcs_scripts.control, on vehicle.Simulation) with no wind, the
paper's force wind, air-velocity wind with drag, and with drag and Dryden turbulence; the hover
voltage with ground effect over height; the battery endurance.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from vehicle import Params, Simulation, hover_rotor_speed_radps, hover_voltage_v
from wire.cli import Parser
from wire import params as wire_params

from .arguments import integer, number

TURBULENCE_W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
"""MIL-F-8785C's wind at 20 ft for each turbulence level; sigma_w = 0.1 W20."""
KT = 0.514444
DRAG = {"DRAG_CDA_X": 0.02, "DRAG_CDA_Y": 0.02, "DRAG_CDA_Z": 0.04}
MAX_HOVER_S = 3600.0
"""hover --seconds at most: an hour of frames through the SITL."""


def sigma_w_mps(level: str) -> float:
    return 0.1 * TURBULENCE_W20_KT[level] * KT


def _fly_hover(client, extra: dict, frames_n: int):
    p = Params()
    wh = hover_rotor_speed_radps(p.airframe)
    for name, value in {"INIT_Z": 10.0, **{f"INIT_W{i}": wh for i in range(1, 5)}, **extra}.items():
        client.set_param(name, value)
    s = client.reset()
    vh = hover_voltage_v(p.airframe)
    rows = [(s.t_s, *s.pos_enu_m, *s.euler_rad)]
    for _ in range(frames_n):
        s = client.step_volts((vh,) * 4)
        rows.append((s.t_s, *s.pos_enu_m, *s.euler_rad))
    return np.array(rows)


def hover(args) -> int:
    from .client import LockstepClient, SitlProcess
    frames_n = int(round(args.seconds / 0.01))
    if args.wind_model == "air":
        wind = {"WIND_MODEL": 1.0, "WIND_SPD": args.wind_speed, "WIND_DIR": 270.0,
                "WIND_TURB": sigma_w_mps(args.turbulence), "WIND_TURB_ALT": 10.0, "WIND_SEED": float(args.seed), **DRAG}
    else:
        wind = {"WIND_ENABLE": 1.0, "WIND_SEED": float(args.seed)}
    with SitlProcess() as sitl, LockstepClient(sitl.address) as c:
        c.connect()
        ideal = _fly_hover(c, {}, frames_n)
        windy = _fly_hover(c, wind, frames_n)
    args.out.mkdir(parents=True, exist_ok=True)
    label = f"{args.wind_model} wind" + (f", {args.turbulence} turbulence" if args.wind_model == "air" else "")
    print("| hover at 10 m, open loop | final drift [m] | max |tilt| [deg] |")
    print("|---|---|---|")
    for name, r in (("paper's ideal model", ideal), (label, windy)):
        drift = np.linalg.norm(r[-1, 1:4] - r[0, 1:4])
        tilt = np.degrees(np.max(np.abs(r[:, 4:6])))
        print(f"| {name} | {drift:.4f} | {tilt:.3f} |")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for r, name, style in ((ideal, "paper's ideal model", "--"), (windy, label, "-")):
        for i, axis in enumerate("xyz"):
            axes[0].plot(r[:, 0], r[:, 1 + i] - r[0, 1 + i], style, label=f"{axis}, {name}")
        axes[1].plot(r[:, 0], np.degrees(r[:, 4]), style, label=f"roll, {name}")
        axes[1].plot(r[:, 0], np.degrees(r[:, 5]), style, label=f"pitch, {name}")
    axes[0].set_title(f"hover, {label}: drift (ENU, x east, y north, z up)")
    axes[0].set_ylabel("displacement [m]")
    axes[1].set_ylabel("angle [deg]")
    axes[1].set_xlabel("t [s]")
    for a in axes:
        a.legend(fontsize=7)
        a.grid(True)
    path = args.out / f"hover_{args.wind_model}_{args.turbulence}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"plot: {path}")
    return 0


def endurance(args) -> int:
    p = Params().replace("ground", enabled=False).replace("battery", enabled=True, capacity_mah=args.capacity)
    wh = hover_rotor_speed_radps(p.airframe)
    p = p.replace("initial", pos_enu_m=(0.0, 0.0, 10.0), rotor_radps=(wh,) * 4)
    sim = Simulation(p)
    vh, vmax = hover_voltage_v(p.airframe), p.airframe.vmax_v
    cutoff = p.battery.cutoff_cell_v * p.battery.cells
    v0, i0, _ = sim.battery
    rows = [(0.0, v0, i0, 1.0, sim.pos_enu_m[2])]
    while True:
        v, i, soc = sim.battery
        if v <= cutoff or sim.t_s > 7200:
            break
        sim.step((min(1.0, vh / v) * vmax,) * 4)   # duty V_h / V_term, commanded as volts of the full scale
        if sim.k % 100 == 0:
            rows.append((sim.t_s, *sim.battery, sim.pos_enu_m[2]))
    r = np.array(rows)
    estimate_s = p.battery.capacity_mah / 1000.0 / i0 * 3600.0
    print("| battery hover | value |")
    print("|---|---|")
    print(f"| pack | {p.battery.cells}S {p.battery.capacity_mah:g} mAh, R {p.battery.r_int_ohm:g} ohm, eta {p.battery.efficiency:g} |")
    print(f"| hover current at full charge | {i0:.3f} A |")
    print(f"| flight time to the cutoff ({cutoff:.1f} V) | {sim.t_s:.1f} s |")
    print(f"| estimate capacity / hover current | {estimate_s:.1f} s |")
    print(f"| charge drawn at the cutoff | {sim.battery_consumed_mah:.1f} mAh ({100 * (1 - sim.battery[2]):.1f} %) |")
    print(f"| altitude change | {sim.pos_enu_m[2] - 10.0:+.4f} m |")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(r[:, 0] / 60, r[:, 1], label="terminal voltage")
    axes[0].axhline(cutoff, ls="--", color="k", label="cutoff")
    axes[0].set_ylabel("V")
    axes[1].plot(r[:, 0] / 60, r[:, 2], label="current")
    axes[1].axhline(i0, ls=":", color="k", label="hover current at full charge")
    axes[1].set_ylabel("A")
    axes[2].plot(r[:, 0] / 60, 100 * r[:, 3], label="state of charge")
    axes[2].set_ylabel("%")
    axes[2].set_xlabel("t [min]")
    axes[0].set_title(f"battery endurance hover: {sim.t_s / 60:.2f} min (estimate {estimate_s / 60:.2f} min)")
    for a in axes:
        a.legend(fontsize=8)
        a.grid(True)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "battery_endurance.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"plot: {path}")
    return 0


def _closed_loop_cases(args) -> dict:
    """The truth of each closed-loop case: (label, wind of the paper's force model on, Params edits)."""
    air = {"model": "air", "speed_mps": args.wind_speed, "dir_deg": 270.0, "turb_alt_m": 10.0}
    drag = {"cda_x_m2": DRAG["DRAG_CDA_X"], "cda_y_m2": DRAG["DRAG_CDA_Y"], "cda_z_m2": DRAG["DRAG_CDA_Z"]}
    return {
        "ideal (no wind)": (False, {}),
        "paper's force wind": (True, {}),
        "drag, still air": (False, {"air": {"model": "air"}, "drag": drag}),
        f"air {args.wind_speed:g} m/s + drag": (False, {"air": air, "drag": drag}),
        f"air + drag + {args.turbulence} turbulence": (False, {"air": {**air, "turb_sigma_mps": sigma_w_mps(args.turbulence)},
                                                               "drag": drag}),
    }


def _fly_closed_loop(name: str, wind: bool, edits: dict, seed: int):
    from .control import missions
    from .control.flying import fly_mission_offline
    from .control.geometric import GeometricController
    from .control.results import flight_metrics
    mission = missions.build(name, wind=wind, seed=seed)
    truth = mission.params
    for section, values in edits.items():
        truth = truth.replace(section, **values)
    truth = truth.replace("wind", seed=seed)   # the seed of the force wind and of the turbulence
    mission = missions.Mission(mission.name, truth, mission.reference, mission.n_frames, mission.motors_off_frame)
    flown = fly_mission_offline(mission, GeometricController(missions.build(name).params))
    e = np.linalg.norm(flown.pos_enu_m - mission.reference_enu_m[:len(flown.pos_enu_m)], axis=1)
    return flight_metrics(mission, flown), mission.t_s[:len(e)], e, flown.error


def physics(args) -> int:
    """The report: closed-loop tracking, ground effect's hover voltage, battery endurance."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from vehicle.ground_effect import gain_closed_form
    args.out.mkdir(parents=True, exist_ok=True)
    cases = _closed_loop_cases(args)
    print("| mission | truth | RMS [mm] | max [mm] | final [mm] | max tilt [deg] |")
    print("|---|---|---|---|---|---|")
    fig, axes = plt.subplots(2, 1, figsize=(8, 7))
    for ax, name in zip(axes, ("line", "circle")):
        for label, (wind, edits) in cases.items():
            m, t, e, error = _fly_closed_loop(name, wind, edits, args.seed)
            print(f"| {name} | {label} | {1e3 * m['rms_m']:.3g} | {1e3 * m['max_m']:.3g} | {1e3 * m['final_m']:.3g} | "
                  f"{m['max_tilt_deg']:.2f} |" + (f" stopped: {error}" if error else ""))
            ax.semilogy(t, np.maximum(e, 1e-6), label=label, lw=1)
        ax.set_title(f"closed-loop {name}: tracking error |p_ref - p|")
        ax.set_ylabel("m")
        ax.grid(True, which="both", alpha=0.4)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    path = args.out / "physics_closed_loop.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"plot: {path}\n")

    p = Params().replace("ground_effect", enabled=True)
    a = p.airframe
    vh = hover_voltage_v(a)
    heights = np.linspace(0.0, 1.0, 201)
    volts = [vh / gain_closed_form(p, float(z)) for z in heights]   # V ~ W^2 ~ T_needed / gain
    print("| height z [m] | hover voltage, ground effect [V] | paper's (no ground effect) [V] | change |")
    print("|---|---|---|---|")
    for z in (0.05, 0.1, 0.2, 0.5, 1.0):
        v = vh / gain_closed_form(p, z)
        print(f"| {z:g} | {v:.4f} | {vh:.4f} | {100 * (v / vh - 1):+.2f} % |")
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(heights, volts, label="with ground effect (Cheeseman-Bennett, capped)")
    ax.axhline(vh, ls="--", color="k", label="the paper's hover voltage")
    ax.set_xlabel("centre-of-mass height z [m]")
    ax.set_ylabel("hover voltage [V]")
    ax.grid(True)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = args.out / "physics_ground_effect.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"plot: {path}\n")
    return endurance(argparse.Namespace(capacity=2200.0, out=args.out))


def add_parsers(sub) -> None:
    """Register hover, endurance and physics on an argparse subparsers object; every option's
    range is the one of the SITL parameter it sets (wire.params), so a bad value is a usage error."""
    ranges = wire_params.BY_NAME
    seed = dict(type=integer(int(ranges["WIND_SEED"].lo), int(ranges["WIND_SEED"].hi)), default=0, metavar="N",
                help=f"seed of the wind and turbulence, {ranges['WIND_SEED'].lo:.0f}..{ranges['WIND_SEED'].hi:.0f} (default 0)")
    turbulence = dict(choices=tuple(TURBULENCE_W20_KT), default="moderate",
                      help="MIL-F-8785C turbulence level of the air wind (default moderate)")
    wind_speed = dict(type=number(ranges["WIND_SPD"].lo, ranges["WIND_SPD"].hi), default=5.0, metavar="M/S",
                      help="mean air wind from the west, m/s (default 5)")
    out = dict(type=Path, default=Path("out/physics"), metavar="DIR", help="output folder (default out/physics)")
    h = sub.add_parser("hover", help="open-loop hover in the paper's or the air-velocity wind")
    h.add_argument("--wind-model", choices=("force", "air"), default="air",
                   help="force: the paper's wind force; air: air-velocity wind with drag (default air)")
    h.add_argument("--turbulence", **turbulence)
    h.add_argument("--wind-speed", **wind_speed)
    h.add_argument("--seconds", type=number(0.0, MAX_HOVER_S, lo_open=True), default=10.0, metavar="S",
                   help=f"duration of each hover, in (0, {MAX_HOVER_S:g}] s (default 10)")
    h.add_argument("--seed", **seed)
    h.add_argument("--out", **out)
    h.set_defaults(run=hover)
    e = sub.add_parser("endurance", help="battery hover until the pack's cutoff")
    e.add_argument("--capacity", type=number(ranges["BAT_CAPACITY"].lo, ranges["BAT_CAPACITY"].hi), default=2200.0,
                   metavar="MAH", help=f"pack capacity, {ranges['BAT_CAPACITY'].lo:.0f}..{ranges['BAT_CAPACITY'].hi:.0f} "
                                       "mAh (default 2200)")
    e.add_argument("--out", **out)
    e.set_defaults(run=endurance)
    r = sub.add_parser("physics", help="report: what each model beyond the paper changes (closed-loop line and "
                                       "circle in air wind with drag and turbulence, ground effect, battery)")
    r.add_argument("--turbulence", **turbulence)
    r.add_argument("--wind-speed", **wind_speed)
    r.add_argument("--seed", **seed)
    r.add_argument("--out", **out)
    r.set_defaults(run=physics)


def main(argv=None) -> int:
    parser = Parser(prog="python -m gcs_scripts.physics_scenarios", name="gcs_scripts", description=__doc__.split("\n\n")[0])
    add_parsers(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
