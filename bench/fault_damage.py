"""The reference controller through faults (docs/faults.md section 5), the line with the paper's
wind, seeds 0..19, on the batch core (a batch per fault: a timeline applies to all its members):

1. one propeller's thrust and torque times F from ONSET_S on, F from 1 down: the worst seed's
   RMS, max and final error and tilt for each F, and the largest damage it rides through with
   RMS <= 3 cm;
2. a table of fault kind x severity x onset: the share of seeds that stay within RMS <= 3 cm, the
   worst seed's maximum error, and the flights per second of the whole table.

Run: .venv/bin/python bench/fault_damage.py [MOTOR]   (MOTOR 1..4, default 1: the front rotor)
"""
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from gcs_scripts.control import flying, missions, results  # noqa: E402
from gcs_scripts.control.geometric import GeometricController  # noqa: E402
from vehicle.faults import Fault  # noqa: E402

SEEDS = range(20)
ONSET_S = 2.0
RMS_LIMIT_M = 0.03
FACTORS = (1.0, 0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55, 0.5, 0.4, 0.3)


TABLE = {"propeller thrust": ("thrust", (0.8, 0.7, 0.6, 0.5)), "slower motor": ("slow", (2.0, 4.0, 8.0, 16.0)),
         "payload picked up [kg]": ("payload", (0.05, 0.1, 0.2, 0.4))}
"""kind -> (vehicle.faults kind, severities); the rotor faults on the motor given."""
ONSETS_S = (2.0, 7.0)


def metrics(mission, faults) -> dict:
    flown = flying.fly_mission_offline(mission, GeometricController(mission.params), seeds=SEEDS, faults=faults)
    m = results.flight_metrics(mission, flown)
    m["error"] = flown.error
    return m


def worst(mission, motor: int, factor: float) -> dict:
    faults = [] if factor == 1.0 else [Fault("thrust", ONSET_S, rotor=motor - 1, value=factor)]
    m = metrics(mission, faults)
    out = {k: float(np.max(v)) for k, v in m.items() if k != "error"}
    out["error"] = m["error"]
    return out


def table(mission, motor: int) -> None:
    print(f"\nfault x severity x onset, seeds 0..19: share of seeds with RMS <= {RMS_LIMIT_M * 1e3:.0f} mm, "
          "worst max error [mm]")
    t0, flights = time.perf_counter(), 0
    print(f"  {'fault':<24s} {'severity':>8s} " + " ".join(f"{f'onset {t:g} s':>22s}" for t in ONSETS_S))
    for name, (kind, severities) in TABLE.items():
        for v in severities:
            cells = []
            for onset in ONSETS_S:
                rotor = None if kind == "payload" else motor - 1
                m = metrics(mission, [Fault(kind, onset, rotor=rotor, value=v)])
                rms = np.nan_to_num(m["rms_m"], nan=np.inf)
                share = float(np.mean(rms <= RMS_LIMIT_M))
                cells.append(f"{share * 100:5.0f} %  {float(np.max(m['max_m'])) * 1e3:10.1f}")
                flights += len(SEEDS)
            print(f"  {name:<24s} {v:>8g} " + " ".join(f"{c:>22s}" for c in cells))
    print(f"  {flights} flights of {mission.n_frames} frames in {time.perf_counter() - t0:.1f} s: "
          f"{flights / (time.perf_counter() - t0):.1f} flights/s")


def main() -> None:
    motor = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    mission = missions.build("line", wind=True)
    print(f"line with the paper's wind, seeds 0..19, propeller {motor} at F from t = {ONSET_S:g} s; worst seed:")
    print(f"  {'F':>5s} {'RMS mm':>9s} {'max mm':>9s} {'final mm':>9s} {'tilt deg':>9s} {'clamped':>8s}")
    rides = None
    for f in FACTORS:
        w = worst(mission, motor, f)
        ok = math.isfinite(w["rms_m"]) and w["rms_m"] <= RMS_LIMIT_M and w["error"] is None
        print(f"  {f:5.2f} {w['rms_m'] * 1e3:9.2f} {w['max_m'] * 1e3:9.2f} {w['final_m'] * 1e3:9.2f} "
              f"{w['max_tilt_deg']:9.1f} {w['clamped_frames']:8.0f}" + ("" if w["error"] is None else f"  {w['error']}"))
        if ok:
            rides = f
    print(f"largest damage ridden through with RMS <= {RMS_LIMIT_M * 1e3:.0f} mm: "
          + ("none" if rides is None else f"F = {rides:.2f} ({(1 - rides) * 100:.0f} % of the propeller's thrust lost)"))
    table(mission, motor)


if __name__ == "__main__":
    main()
