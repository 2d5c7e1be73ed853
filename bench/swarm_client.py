"""The swarm client's CPU per member frame (`gcs_scripts swarm circle`'s flight: the link and the
vectorised reference controller), optionally next to another checkout's, measured in one run
(`python bench/swarm_client.py`).

Each flight is a process of its own that imports the client of one checkout (this one, or the
one of `--baseline DIR`, e.g. `git worktree add /tmp/base HEAD~5`) and flies the circle, no wind,
on a `python -m sitl --fleet` process of that checkout for F frames (setup left out), the
members in the groups that checkout's client drives them in by default (one, before the groups). Per N and
round, alternating the checkouts so that a change of the machine's load falls on both: the
client's CPU (utime + stime) per member frame, us, and the real-time factor (100 Hz frames).
The last lines per N: ours over the baseline's client CPU (the median of the rounds' ratios, and
of the best rounds), and whether both flew the same positions bit for bit.

    python bench/swarm_client.py [--members 100,1000] [--frames F] [--rounds R] [--baseline DIR]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fly(root: str, n: int, frames: int, instance: int) -> dict:
    """In this process: the flight with the client of checkout `root` (imported from there)."""
    sys.path.insert(0, root)
    from gcs_scripts.control import loader
    from gcs_scripts.swarm import flight, sitls
    from gcs_scripts.swarm.formation import formation
    try:
        from gcs_scripts.swarm.groups import GroupedLink as link_type     # its default groups by N
    except ImportError:                                                  # a checkout before the groups
        from gcs_scripts.swarm.link import SwarmLink as link_type

    f = formation("circle", n, 2.0)
    with sitls.FleetSitl(instance, f.offsets_ne_m) as s, link_type(s.addresses, timeout_s=2.0) as link:
        flown = flight.fly(f, link, loader.controller_class(loader.DEFAULT), False, 0, frames)
    member_frames = n * (len(flown.t_s) - 1)
    return {"client_us": 1e6 * flown.cpu_s / member_frames, "rtf": flown.real_time_factor, "error": flown.error,
            "positions": hashlib.sha256(flown.pos_local_enu_m.tobytes()).hexdigest()}


def flown(root: Path, n: int, frames: int, tries: int = 3) -> dict:
    """One flight in a process of its own, its working directory `root` (so that `python -m sitl`
    is that checkout's); tried again (up to `tries` in all) if it fails, e.g. when another program
    took the free ports found for it before its SITL bound them."""
    sys.path.insert(0, str(ROOT / "bench"))
    from fleet import free_instance

    for _ in range(tries):
        out = subprocess.run([sys.executable, __file__, "--fly", str(root), str(n), str(frames),
                              str(free_instance(n, 999))], cwd=root, capture_output=True, text=True, check=False)
        if not out.returncode:
            return json.loads(out.stdout.strip().splitlines()[-1])
        why = (out.stderr.strip().splitlines() or ["?"])[-1]
        print(f"  the flight with {root}'s client failed: {why}", file=sys.stderr)
    raise RuntimeError(f"the flight with {root}'s client failed {tries} times: {why}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--members", default="100,1000", help="the swarm sizes, comma-separated")
    p.add_argument("--frames", type=int, default=300, help="frames per flight (default 300; a third at N >= 1000)")
    p.add_argument("--rounds", type=int, default=3, help="flights of each checkout per N, alternating")
    p.add_argument("--baseline", metavar="DIR", help="also fly the client of this checkout and print ours / its")
    p.add_argument("--fly", nargs=4, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.fly:
        root, n, frames, instance = args.fly
        print(json.dumps(fly(root, int(n), int(frames), int(instance))))
        return 0
    trees = {"ours": ROOT}
    if args.baseline:
        trees["baseline"] = Path(args.baseline).resolve()
    print("load average (1, 5, 15 min) at the start: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(f"{'N':>5} {'client':>9} {'CPU us per member frame':>24} {'real time':>10}")
    for n in (int(x) for x in args.members.split(",")):
        frames = args.frames if n < 1000 else max(1, args.frames // 3)
        rows = {name: [] for name in trees}
        for _ in range(args.rounds):
            for name, root in trees.items():
                row = flown(root, n, frames)
                rows[name].append(row)
                print(f"{n:>5} {name:>9} {row['client_us']:>24.1f} {row['rtf']:>9.2f}x"
                      + (f"  stopped: {row['error']}" if row["error"] else ""))
        if args.baseline:
            ratios = [o["client_us"] / b["client_us"] for o, b in zip(rows["ours"], rows["baseline"])]
            best = {name: min(r["client_us"] for r in rs) for name, rs in rows.items()}
            same = {r["positions"] for rs in rows.values() for r in rs}
            print(f"{n:>5} ours / baseline client CPU: {statistics.median(ratios):.2f} (median of the rounds, "
                  f"range {min(ratios):.2f}-{max(ratios):.2f}; best rounds {best['ours']:.1f} us / "
                  f"{best['baseline']:.1f} us = {best['ours'] / best['baseline']:.2f}); positions "
                  + ("the same bit for bit" if len(same) == 1 else "DIFFER"))
    print("load average (1, 5, 15 min) at the end: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
