"""Issue 20's ArduCopter fleet acceptance: N real ArduCopters in one world take off, hold and land.

    python bench/ardupilot_fleet.py --arducopter ~/ardupilot/build/sitl/bin/arducopter [--n 1 2 4 8]

For each N: one `python -m sitl --ardupilot --fleet N --instance K --no-zenoh` (the strict world,
SIM_RATE_HZ 1200, grid spacing 2 m) and N ArduCopters (`--model JSON:127.0.0.1 -I K+i`, each
with its member's home, `--speedup S`), each flown by the flight check's sequence in a thread of
its own (sitl/profiles/ardupilot/flight_check.py: GUIDED, take-off to 2.5 m, a 20 s hold judged on
ArduPilot's estimate and on our truth, land, disarm). The real-time factor is the slope of the
slowest member's sim time against wall time, from 5 s of sim time to the first landing command;
the whole run's sim / wall beside it, and over the same span the CPU seconds per simulated second
of our fleet, of the ArduCopters and of this process (the N flight checks' MAVLink links). Figures
in --figures (every member's altitude, truth) and a JSON summary per N on stdout.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from sitl.geo import Home  # noqa: E402
from sitl.profiles.ardupilot.flight_check import Flight, fly  # noqa: E402
from wire.fleet import grid_offsets_ne  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = 1200
WAITS_AS_AT_SPEEDUP = 1.0
"""The flight check's wall-clock waits are sized for a flight at this speed (its wall_factor: 4x
the longest), so that a fleet slower than real time still holds its whole 20 s."""
"""ArduCopter's SIM_RATE_HZ (its default): frames per second of sim time of each member."""


def member_home(i: int, n: int) -> str:
    """LAT,LON,ALT of member i of N: the SITL's default home moved by its grid offset."""
    home = Home()
    lat, lon = home.projection.reproject(*grid_offsets_ne(n)[i])
    return f"{lat:.8f},{lon:.8f},{home.alt_m}"


def run(n: int, args) -> dict:
    workdir = Path(args.workdir) / f"n{n}"
    workdir.mkdir(parents=True, exist_ok=True)
    wall0 = time.monotonic()
    sitl = subprocess.Popen([sys.executable, "-m", "sitl", "--ardupilot", "--fleet", str(n), "--instance",
                             str(args.instance), "--no-zenoh", "--log-level", "info", *args.sitl_args.split()], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=open(workdir / "sitl.log", "w"))
    time.sleep(2.0)
    flights: list[Flight] = []
    results: dict[int, dict] = {}
    try:
        for i in range(n):
            flights.append(Flight(args.arducopter, args.defaults, args.instance + i, workdir / f"m{i}", args.speedup,
                                  start_sitl=False, home=member_home(i, n)))

        if args.measure_s:
            return measure(n, flights, args.measure_s, sitl.pid)

        def fly_one(i: int) -> None:
            try:
                ok, figures = fly(flights[i], WAITS_AS_AT_SPEEDUP)
                results[i] = {"ok": ok, **figures}
            except RuntimeError as e:
                results[i] = {"ok": False, "error": str(e)}

        threads = [threading.Thread(target=fly_one, args=(i,), daemon=True) for i in range(n)]
        for t in threads:
            t.start()
        clock = []   # (wall s, the slowest member's sim s, CPU s of: our fleet, the ArduCopters, this process)
        while any(t.is_alive() for t in threads):
            time.sleep(1.0)
            clock.append((time.monotonic() - wall0, min(f.sim_s for f in flights), cpu_s(sitl.pid),
                          sum(cpu_s(f.ap.pid) for f in flights), time.process_time()))
        wall_s = time.monotonic() - wall0
    finally:
        for f in flights:
            f.close()
        sitl.terminate()
        try:
            sitl.wait(10)
        except subprocess.TimeoutExpired:
            sitl.kill()
    first_land_s = min((r["events_s"]["land"] for r in results.values() if "events_s" in r), default=math.inf)
    span = [c for c in clock if 5.0 <= c[1] <= first_land_s]
    ok = len(span) > 1 and span[-1][0] > span[0][0] and span[-1][1] > span[0][1]
    rtf = (span[-1][1] - span[0][1]) / (span[-1][0] - span[0][0]) if ok else math.nan
    cpu = {name: (span[-1][k] - span[0][k]) / (span[-1][1] - span[0][1]) if ok else math.nan
           for k, name in ((2, "fleet"), (3, "arducopters"), (4, "flight_checks"))}
    summary = {"n": n, "passed": sum(1 for r in results.values() if r["ok"]), "realtime_factor": rtf,
               "cpu_s_per_sim_s": cpu, "sim_s": min(f.sim_s for f in flights), "wall_s": wall_s, "members": results}
    summary["figure_data"] = [{"t_s": f.truth.t_s, "alt_m": [-p[2] for p in f.truth.pos_ned_m]} for f in flights]
    return summary


def cpu_s(pid: int) -> float:
    """utime + stime of a process (all its threads), s, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(n: int, flights: list[Flight], wall_s: float, sitl_pid: int) -> dict:
    """The real-time factor of the lock-step alone (no flight: the ArduCopters wait on the ground
    for their GPS and EKF): the slowest member's sim time over wall_s seconds of wall time, after
    5 s for every link to come up; beside it where the CPU went, per frame of one member (a frame
    is 1 / SIM_RATE_HZ of sim time): each ArduCopter's own (utime + stime), our fleet process's,
    and what both need per second of sim time (CPU-s per sim s: above 2 on two cores, no 1x)."""
    def slowest() -> float:
        for f in flights:
            f.pump(0.05)
        return min(f.truth.t_s[-1] if f.truth.t_s else 0.0 for f in flights)

    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        slowest()
    pids = [sitl_pid] + [f.ap.pid for f in flights]
    sim0, wall0, cpu0 = slowest(), time.monotonic(), [cpu_s(p) for p in pids]
    while time.monotonic() < wall0 + wall_s:
        sim1 = slowest()
    wall1, cpu1 = time.monotonic(), [cpu_s(p) for p in pids]
    frames = (sim1 - sim0) * RATE_HZ
    cpu = [b - a for a, b in zip(cpu0, cpu1)]
    return {"n": n, "measure_wall_s": wall1 - wall0, "sim_advance_s": sim1 - sim0,
            "realtime_factor": (sim1 - sim0) / (wall1 - wall0),
            "fleet_cpu_us_per_frame": 1e6 * cpu[0] / (n * frames) if frames else math.nan,
            "arducopter_cpu_us_per_frame": [round(1e6 * c / frames, 1) if frames else math.nan for c in cpu[1:]],
            "cpu_s_per_sim_s": {"fleet": cpu[0] / (sim1 - sim0), "arducopters": sum(cpu[1:]) / (sim1 - sim0)}
            if sim1 > sim0 else {},
            "loadavg": os.getloadavg()}


def figure(summaries: list[dict], out: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(summaries), 1, figsize=(8, 2.0 * len(summaries) + 0.6), sharex=True, squeeze=False)
    for ax, s in zip(axes[:, 0], summaries):
        for i, d in enumerate(s["figure_data"]):
            ax.plot(d["t_s"], d["alt_m"], lw=0.9, label=f"member {i}")
        ax.set_ylabel(f"N = {s['n']}\naltitude [m]")
        ax.set_title(f"N = {s['n']}: {s['passed']} of {s['n']} passed, {s['realtime_factor']:.2f}x real time",
                     fontsize=8)
    axes[-1, 0].set_xlabel("sim time [s] (truth: our SITL)")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "ardupilot_fleet.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arducopter", required=True, type=Path)
    p.add_argument("--defaults", type=Path, default=None, help="copter.parm (default: of the binary's checkout)")
    p.add_argument("--n", type=int, nargs="+", default=[1, 2, 4, 8])
    p.add_argument("--speedup", type=float, default=10.0, help="ArduPilot's --speedup (default 10)")
    p.add_argument("--instance", type=int, default=20, help="the first member's instance (default 20)")
    p.add_argument("--workdir", default="/tmp/quadsitl-ardupilot-fleet")
    p.add_argument("--figures", default=str(ROOT / "docs" / "figures"))
    p.add_argument("--sitl-args", default="", help="more options of the fleet process, e.g. '--spin-us 0'")
    p.add_argument("--measure-s", type=float, default=0.0,
                   help="only measure the real-time factor over this many wall seconds, no flight")
    args = p.parse_args()
    args.arducopter = args.arducopter.resolve()
    if args.defaults is None:
        args.defaults = args.arducopter.parents[3] / "Tools" / "autotest" / "default_params" / "copter.parm"
    summaries = []
    for n in args.n:
        s = run(n, args)
        summaries.append(s)
        print(json.dumps({k: v for k, v in s.items() if k != "figure_data"}, indent=1, default=str), flush=True)
    if args.measure_s:
        return 0
    print("figure:", figure(summaries, Path(args.figures)))
    return 0 if all(s["passed"] == s["n"] for s in summaries) else 1


if __name__ == "__main__":
    sys.exit(main())
