"""The fleet's world stepping its members one by one or on the batch core (sitl/world.py,
vehicle.Simulation.step_together), each frame's state bundle packed as a member's link asks for it
(sitl.core.VehicleCore.bundle: one by one, or all at once on the batch core), no sockets: member
frames per second of each, by N, in one run. Sets World's BATCH_MIN: the smallest N from which
the batch core is faster.

    python bench/fleet_core.py
"""
from __future__ import annotations

import time

from sitl.geo import Home
from sitl.telemetry import NullTelemetry
from sitl.world import MemberCore, World
from vehicle import Params, hover_voltage_v

SIZES = (1, 2, 4, 8, 16, 32, 100, 1000)
SECONDS = 0.6


def rate(n: int, batch: bool) -> float:
    """Member frames per second of a strict world of n members, bundles packed."""
    world = World(batch_min=1 if batch else 10 ** 9)
    members = [world.add(MemberCore(Params(), Home(), 1, NullTelemetry()), str(i)) for i in range(n)]
    volts = (hover_voltage_v(Params().airframe),) * 4
    frames, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < SECONDS:
        for m in members:
            world.submit(m, volts, m.core.bundle)
        frames += world.advance().frames
    return frames / (time.perf_counter() - t0)


def main() -> None:
    print(f"{'N':>5} {'one by one /s':>14} {'batch /s':>10} {'batch/one':>9}")
    for n in SIZES:
        one, batch = rate(n, False), rate(n, True)
        print(f"{n:5d} {one:14.0f} {batch:10.0f} {batch / one:9.2f}")


if __name__ == "__main__":
    main()
