"""Bench: the Monte Carlo of the 14 s line with wind, 1,000 seeds, on the vectorised core, open
loop and closed loop (the reference controller, the state as float32 as on the wire).

Targets: open loop at most 2 s, closed loop at most 5 s on the project's machine (2 cores). Printed,
not asserted: the machine is shared.  Run: .venv/bin/python bench/montecarlo.py [N_SEEDS]
"""
import sys
import time

from gcs_scripts import montecarlo
from gcs_scripts.openloop import scenarios
from gcs_scripts.control import missions
from gcs_scripts.control.geometric import GeometricController


def best_of(n: int, run) -> tuple[float, object]:
    """(the shortest of n wall times of run(), s; its result)."""
    best, out = float("inf"), None
    for _ in range(n):
        t0 = time.perf_counter()
        out = run()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    plan = scenarios.build("line", wind=True)
    mission = missions.build("line", wind=True)
    controller = GeometricController(mission.params)
    montecarlo.run(plan.shortened(10), range(n))  # warm-up: imports, caches
    montecarlo.run_closed_loop(mission.shortened(10), controller, range(n))
    open_s, mc = best_of(3, lambda: montecarlo.run(plan, range(n)))
    closed_s, cl = best_of(3, lambda: montecarlo.run_closed_loop(mission, controller, range(n)))
    rms, rms_cl = montecarlo.summary(mc)["rms_m"], montecarlo.summary(cl)["rms_m"]
    print(f"montecarlo line, {n} seeds x {plan.n_frames} frames, best of 3: open loop {open_s:.2f} s "
          f"({n * plan.n_frames / open_s / 1e6:.2f} M vehicle-frames/s; target <= 2 s; RMS p50 {rms['p50']:.2f} m), "
          f"closed loop {closed_s:.2f} s ({n * mission.n_frames / closed_s / 1e6:.2f} M vehicle-frames/s; "
          f"target <= 5 s; RMS p50 {rms_cl['p50'] * 1e3:.2f} mm)")


if __name__ == "__main__":
    main()
