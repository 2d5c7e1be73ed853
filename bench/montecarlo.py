"""Bench: the Monte Carlo of the 14 s line with wind, 1,000 seeds, on the vectorised core.

Target: at most 2 s on the project's machine. Printed, not asserted: the machine is shared.
Run: .venv/bin/python bench/montecarlo.py [N_SEEDS]
"""
import sys
import time

from gcs_scripts import montecarlo, scenarios


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    plan = scenarios.build("line", wind=True)
    montecarlo.run(plan.shortened(10), range(n))  # warm-up: imports, caches
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        mc = montecarlo.run(plan, range(n))
        best = min(best, time.perf_counter() - t0)
    rms = montecarlo.summary(mc)["rms_m"]
    print(f"montecarlo line, {n} seeds x {plan.n_frames} frames: best of 3 {best:.2f} s "
          f"({n * plan.n_frames / best / 1e6:.2f} M vehicle-frames/s); target <= 2 s; "
          f"RMS p50 {rms['p50']:.2f} m")


if __name__ == "__main__":
    main()
