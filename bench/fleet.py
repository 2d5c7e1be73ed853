"""A fleet in one process against the same vehicles as separate processes, the swarm client's work
included, measured side by side in one run (`python bench/fleet.py`).

For each N: `python -m gcs_scripts swarm circle`'s flight (gcs_scripts.swarm, the reference
controller vectorised over the members, the members in G groups pipelined with the SITLs, a
socket each: --groups, default the client's by N) of F frames on
- fleet: one `python -m sitl --fleet FILE` process serving every member (when this tree's SITL
  has --fleet; the row says so otherwise),
- separate: N `python -m sitl --instance K+i` processes (up to --max-separate members: beyond,
  N interpreters do not fit this machine's two cores and memory in a useful time).
Per row: the real-time factor (simulated seconds over the wall seconds of the frames, 100 Hz
frames) and the CPU seconds per member per simulated second, the client's (this process) plus the
SITLs' (their utime + stime from /proc/PID/stat over the same frames; setup and start-up are
left out); then each one's CPU per member frame, us. The last lines: the load average, and the
fleet's real-time factor over the separate processes' at N = 10 (issue 20 asks >= 1.5). Rounds
alternate the modes so that a change of the machine's load falls on both.

    python bench/fleet.py [--members 1,10,100,1000] [--frames F] [--max-separate N] [--rounds R] [--groups G]
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from gcs_scripts.client import SitlError  # noqa: E402
from gcs_scripts.control import loader  # noqa: E402
from gcs_scripts.swarm import flight, sitls  # noqa: E402
from gcs_scripts.swarm.formation import formation  # noqa: E402
from gcs_scripts.swarm.groups import GroupedLink  # noqa: E402

TICKS_S = os.sysconf("SC_CLK_TCK")


def _cpu_s(pids) -> float:
    """utime + stime of the processes, s (a process that is gone counts 0)."""
    total = 0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])
    return total / TICKS_S


def _free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(n: int, last: int, wait_s: float = 60.0) -> int:
    """The first instance K whose udp ports 14560+K..K+n-1 are free (other programs on this
    machine take some for a while: looked for again for up to wait_s)."""
    deadline = time.monotonic() + wait_s
    while True:
        k = 0
        while k + n - 1 <= last:
            busy = [i for i in range(n) if not _free(sitls.BASE_PORT + k + i)]
            if not busy:
                return k
            k += busy[-1] + 1
        if time.monotonic() > deadline:
            raise SitlError(f"no {n} free udp ports from {sitls.BASE_PORT} on within {wait_s:g} s")
        time.sleep(1.0)


def has_fleet() -> bool:
    """Whether this tree's `python -m sitl` knows --fleet."""
    out = subprocess.run([sys.executable, "-m", "sitl", "--help"], capture_output=True, text=True).stdout
    return "--fleet" in out


def fly_once(mode: str, n: int, frames: int, groups: int | None = None) -> dict:
    """One swarm flight of n members on `mode`'s SITLs, driven in `groups` groups (None: the
    client's default for n): its measures."""
    f = formation("circle", n, 2.0)
    started = sitls.FleetSitl if mode == "fleet" else sitls.SeparateSitls
    marks = {}
    instance = free_instance(n, 999 if mode == "fleet" else 99)
    with started(instance, f.offsets_ne_m) as s, GroupedLink(s.addresses, groups, timeout_s=2.0) as link:
        pids = [p.pid for p in s.procs]
        flown = flight.fly(f, link, loader.controller_class(loader.DEFAULT), False, 0, frames,
                           mark=lambda label: marks.__setitem__(label, _cpu_s(pids)))
    sim_s = float(flown.t_s[-1])
    sitl_cpu = marks["stop"] - marks["start"]
    member_frames = n * (len(flown.t_s) - 1)
    return {"mode": mode, "n": n, "sim_s": sim_s, "wall_s": flown.wall_s, "client_cpu_s": flown.cpu_s,
            "sitl_cpu_s": sitl_cpu, "rtf": flown.real_time_factor,
            "cpu_per_member": (flown.cpu_s + sitl_cpu) / (n * sim_s),
            "client_us": 1e6 * flown.cpu_s / member_frames, "sitl_us": 1e6 * sitl_cpu / member_frames,
            "groups": len(link.links), "error": flown.error}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--members", default="1,10,100,1000", help="the fleet sizes, comma-separated")
    p.add_argument("--frames", type=int, default=300, help="frames per flight (default 300: 3 s simulated)")
    p.add_argument("--max-separate", type=int, default=100, help="the largest N flown as separate processes")
    p.add_argument("--rounds", type=int, default=1, help="flights per mode and N (alternating); the best counts")
    p.add_argument("--groups", type=int, help="the groups the client drives the members in, pipelined with the "
                   "SITLs (default the client's by N: gcs_scripts.swarm.groups.default_groups)")
    args = p.parse_args(argv)
    sizes = [int(x) for x in args.members.split(",")]
    modes = ["fleet"] if has_fleet() else []
    if not modes:
        print("fleet: this tree's python -m sitl has no --fleet: separate processes only")
    modes.append("separate")
    best: dict = {}
    for n in sizes:
        frames = args.frames if n < 1000 else max(1, args.frames // 3)
        for _ in range(args.rounds):
            for mode in modes:
                if mode == "separate" and n > args.max_separate:
                    continue
                try:
                    row = fly_once(mode, n, frames, None if args.groups is None else min(args.groups, n))
                except SitlError as e:
                    print(f"  {mode:>8} N={n:<5} failed: {e}", file=sys.stderr)
                    continue
                key = (mode, n)
                if key not in best or row["rtf"] > best[key]["rtf"]:
                    best[key] = row
                print(f"  {mode:>8} N={n:<5} G={row['groups']:<3} {row['rtf']:6.2f}x real time ({row['sim_s']:.2f} s in "
                      f"{row['wall_s']:.2f} s)", file=sys.stderr)
    print(f"{'mode':>9} {'N':>5} {'real time':>10} {'CPU s per member per sim s':>28} {'client':>8} {'SITLs':>8}"
          f" {'client us':>10} {'SITLs us':>9} (CPU per member frame)")
    for (mode, n), r in sorted(best.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        print(f"{mode:>9} {n:>5} {r['rtf']:>9.2f}x {r['cpu_per_member']:>28.4f} {r['client_cpu_s']:>7.2f}s "
              f"{r['sitl_cpu_s']:>7.2f}s {r['client_us']:>10.1f} {r['sitl_us']:>9.1f}")
    print("groups (the client's, pipelined with the SITLs): " + ", ".join(
        f"N={n} G={r['groups']}" for (mode, n), r in sorted(best.items(), key=lambda kv: kv[0][1]) if mode == "fleet"))
    print("load average (1, 5, 15 min) at the end: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    for n in sizes:
        if n > args.max_separate:
            print(f"separate N={n}: not flown (over --max-separate {args.max_separate})")
    if ("fleet", 10) in best and ("separate", 10) in best:
        ratio = best[("fleet", 10)]["rtf"] / best[("separate", 10)]["rtf"]
        print(f"fleet / separate at N = 10: {ratio:.2f}x the real-time factor (issue 20 asks >= 1.5)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
