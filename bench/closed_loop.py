"""Bench: the closed loop's targets (docs/control.md section 5), printed next to each figure.

- line and circle with the paper's wind, seeds 0..19, on the batch core with the state as float32
  (what a MAVLink client sees): worst RMS / max / final error, tilt, clamped frames; no wind;
  the mismatched models (both signs), a frame of extra delay;
- take-off with wind, seeds 0..19: hold RMS, touchdown speed, bounce;
- the Monte Carlo of 1,000 seeds of the 14 s line, closed loop (gcs_scripts.montecarlo): wall time;
- the lock-step client through a SITL, open loop and with the reference controller, 600 frames in
  turn, ROUNDS times: the best steps/s of each and their ratio.
Printed, not asserted: the machine is shared.  Run: .venv/bin/python bench/closed_loop.py [MC_SEEDS]
"""
import sys
import time

from gcs_scripts import montecarlo
from gcs_scripts.client import LockstepClient, SitlProcess
from gcs_scripts.control import flying, missions, robustness
from gcs_scripts.control.geometric import GeometricController
from gcs_scripts.openloop import scenarios
from gcs_scripts.openloop.schedule import fly_schedule_mavlink

ROUNDS = 5
"""Lock-step rounds, open and closed loop in turn; the best of each is printed (the machine is shared)."""


def worst(mission, case) -> dict:
    return robustness.worst(mission, case, wire_state=True)


def main() -> None:
    n_mc = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    for name in ("line", "circle"):
        w = worst(missions.build(name, wind=True), "nominal")
        print(f"{name}, wind, seeds 0..19: RMS {w['rms_m'] * 1e3:.2f} mm (target <= 10, stretch <= 2), max "
              f"{w['max_m'] * 1e3:.2f} mm (<= 30), final {w['final_m'] * 1e3:.2f} mm (<= 20), tilt "
              f"{w['max_tilt_deg']:.1f} deg (<= 12), clamped frames {w['clamped_frames']:.0f} (0)")
        w = worst(missions.build(name, wind=False), "nominal")
        print(f"{name}, no wind: RMS {w['rms_m'] * 1e3:.4f} mm (target <= 1)")
        for case in ("model +", "model -", "one frame of extra delay"):
            w = worst(missions.build(name, wind=True), case)
            print(f"{name}, wind, {case}: RMS {w['rms_m'] * 1e3:.2f} mm (target <= 10, stretch <= 3 for the models), "
                  f"max {w['max_m'] * 1e3:.2f} mm, clamped {w['clamped_frames']:.0f}")
    w = worst(missions.build("takeoff", wind=True), "nominal")
    print(f"takeoff, wind, seeds 0..19: hold RMS {w['hold_rms_m'] * 1e3:.2f} mm (target <= 10), touchdown "
          f"{w['touchdown_mps']:.3f} m/s (<= 0.1), bounce {w['bounce_m'] * 1e3:.2f} mm (<= 20), clamped after "
          f"spin-up {w['clamped_frames']:.0f}")

    line = missions.build("line", wind=True)
    c = GeometricController(line.params)
    montecarlo.run_closed_loop(line.shortened(10), c, range(n_mc))  # warm-up
    t0 = time.perf_counter()
    montecarlo.run_closed_loop(line, c, range(n_mc))
    print(f"montecarlo line closed loop, {n_mc} seeds x {line.n_frames} frames: {time.perf_counter() - t0:.2f} s "
          f"(target <= 5 s)")

    plan = scenarios.build("line", wind=True).shortened(600)
    short = line.shortened(600)
    with SitlProcess() as sitl, LockstepClient(sitl.address) as client:
        client.connect()
        rates = {"open loop": [], "closed loop": []}
        for _ in range(ROUNDS):
            t0 = time.perf_counter()
            fly_schedule_mavlink(plan, client)
            rates["open loop"].append(plan.n_frames / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            flying.fly_mission_mavlink(short, GeometricController(short.params), client)
            rates["closed loop"].append(short.n_frames / (time.perf_counter() - t0))
    open_rate, closed_rate = max(rates["open loop"]), max(rates["closed loop"])
    print(f"lock-step through a SITL: open loop {open_rate:.0f} steps/s, closed loop {closed_rate:.0f} steps/s, "
          f"ratio {closed_rate / open_rate:.2f} (target >= 0.7)")


if __name__ == "__main__":
    main()
