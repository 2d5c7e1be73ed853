"""What the vehicle's faults (vehicle/faults.py) cost, measured in one run (`python bench/faults.py [REV]`).

1. Faults off: Simulation.step of this tree next to the same step of revision REV (default `main`;
   its vehicle/ exported with `git archive` to a temporary folder), single vehicle and a batch of
   1000, in alternating subprocess rounds (CPU time, median of the rounds' ratios): the frame
   clock's one comparison per step is all that faults off may cost.
2. Faults on: a propeller at 70 % and a slower motor acting (the generated substep rebuilt with
   per-rotor coefficients) next to no fault, in this tree, alternating rounds.
"""
from __future__ import annotations

import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROUNDS = 5

STEP = r'''
import sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from vehicle import Params, Simulation, hover_voltage_v
p = Params()
n = None if sys.argv[2] == "1" else int(sys.argv[2])
kw = {}
if sys.argv[3] == "on":
    from vehicle.faults import Fault
    kw["faults"] = [Fault("thrust", 0.0, rotor=0, value=0.7), Fault("slow", 0.0, rotor=1, value=2.0)]
sim = Simulation(p, n=n, **kw)
v = hover_voltage_v(p.airframe)
volts = (v,) * 4 if n is None else tuple(np.full(n, v) for _ in range(4))
frames = 20000 if n is None else 2000
for _ in range(200):
    sim.step(volts)
t0 = time.process_time()
for _ in range(frames):
    sim.step(volts)
print((time.process_time() - t0) / frames)
'''


def step_s(tree: Path, n: str, faults: str) -> float:
    out = subprocess.run([sys.executable, "-c", STEP, str(tree), n, faults], capture_output=True, text=True, check=True)
    return float(out.stdout)


def compare(label: str, a: tuple, b: tuple, n: str) -> None:
    """a, b: (name, tree, faults); alternating rounds, the median of the rounds' ratios b / a."""
    ta, tb = [], []
    for _ in range(ROUNDS):
        ta.append(step_s(a[1], n, a[2]))
        tb.append(step_s(b[1], n, b[2]))
    ratios = [y / x for x, y in zip(ta, tb)]
    print(f"  {label:<22s} N={n:<5s} {a[0]} {statistics.median(ta) * 1e6:8.2f} us   {b[0]} "
          f"{statistics.median(tb) * 1e6:8.2f} us   ratio {statistics.median(ratios):5.3f} "
          f"(rounds {', '.join(f'{r:.3f}' for r in ratios)})")


def main() -> None:
    rev = sys.argv[1] if len(sys.argv) > 1 else "main"
    with tempfile.TemporaryDirectory() as tmp:
        archive = Path(tmp) / "rev.tar"
        got = subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), rev, "vehicle"],
                             capture_output=True, text=True)
        print(f"Simulation.step, CPU time per frame, median of {ROUNDS} alternating rounds:")
        if got.returncode != 0:
            print(f"  faults off vs {rev}: skipped, git archive {rev} failed: {got.stderr.strip()}")
        else:
            with tarfile.open(archive) as t:
                t.extractall(tmp, filter="data")
            for n in ("1", "1000"):
                compare("faults off vs " + rev, (rev, Path(tmp), "off"), ("this tree", ROOT, "off"), n)
        for n in ("1", "1000"):
            compare("faults on vs off", ("off", ROOT, "off"), ("on", ROOT, "on"), n)


if __name__ == "__main__":
    main()
