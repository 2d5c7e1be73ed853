"""System identification targets (docs/identification.md section 6): 40 s excitation flights through
SITLs started here, a vehicle off the paper's (mass 0.6 kg, Izz +20 %, Bm -10 %), without and with
the paper's wind; each log fitted, every group and physical parameter's error printed next to its
target, the fit time, and the round trip (the identified vehicle replaying the same commands).

    .venv/bin/python bench/identify.py [--out DIR]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs_scripts.identify import cli  # noqa: E402
from vehicle import Params, load_params  # noqa: E402

TARGETS = {"am2": 1e-5, "bm": 1e-5, "b_over_m": 1e-5, "lb_ixx": 1e-5, "lb_iyy": 1e-5, "d_izz": 1e-5,
           "jr_ixx": 1e-4, "jr_iyy": 1e-4, "iyz_ixx": 1e-4, "izx_iyy": 1e-4, "ixy_izz": 1e-4,
           "izz_kgm2": 1e-4, "rotor_inertia_kgm2": 1e-4, "drag_coeff_d": 1e-4}
WIND_B_OVER_M = 1e-2
ACCEL_B_OVER_M = 1e-4
FIT_S = 2.0


def groups_of(a) -> dict:
    lb = a.arm_length_m * a.thrust_coeff_b
    return {"am2": a.motor_am2_per_rad, "bm": a.motor_bm_radps2_per_v, "b_over_m": a.thrust_coeff_b / a.mass_kg,
            "lb_ixx": lb / a.ixx_kgm2, "lb_iyy": lb / a.iyy_kgm2, "d_izz": a.drag_coeff_d / a.izz_kgm2,
            "jr_ixx": a.rotor_inertia_kgm2 / a.ixx_kgm2, "jr_iyy": a.rotor_inertia_kgm2 / a.iyy_kgm2,
            "iyz_ixx": (a.iyy_kgm2 - a.izz_kgm2) / a.ixx_kgm2, "izx_iyy": (a.izz_kgm2 - a.ixx_kgm2) / a.iyy_kgm2,
            "ixy_izz": (a.ixx_kgm2 - a.iyy_kgm2) / a.izz_kgm2}


def gcs(*argv) -> str:
    r = subprocess.run([sys.executable, "-m", "gcs_scripts", "identify", *argv], capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"bench/identify: {' '.join(argv[:1])} failed: {r.stderr.strip()}")
    return r.stdout


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path(tempfile.mkdtemp(prefix="identify_")))
    out = ap.parse_args().out
    a = Params().airframe
    truth_file = out / "truth.toml"
    out.mkdir(parents=True, exist_ok=True)
    truth_file.write_text(f"[airframe]\nmass_kg = 0.6\nizz_kgm2 = {1.2 * a.izz_kgm2!r}\n"
                          f"motor_bm_radps2_per_v = {0.9 * a.motor_bm_radps2_per_v!r}\n")
    truth = load_params(truth_file).airframe
    true = {**groups_of(truth), **{k: getattr(truth, k) for k in ("izz_kgm2", "rotor_inertia_kgm2", "drag_coeff_d")}}
    rows = []
    for case, wind in (("no wind", ()), ("wind", ("--wind",))):
        d = out / case.replace(" ", "_")
        print(gcs("fly", "--out", str(d), "--params", str(truth_file), *wind).strip())
        t0 = time.perf_counter()
        ident, _, _ = cli.identify(d / "excitation.tlog", truth.mass_kg, truth.arm_length_m)
        fit_s = time.perf_counter() - t0
        got = {**{k: v for k, (v, _) in ident.groups.items()}, **{k: v for k, (v, _) in ident.physical.items()}}
        for name, target in TARGETS.items():
            if wind and name in ("b_over_m", "izz_kgm2", "rotor_inertia_kgm2", "drag_coeff_d"):
                target = WIND_B_OVER_M
            err = abs(got[name] - true[name]) / (abs(true[name]) or 1.0)
            rows.append((case, name, err, target))
        err = abs(ident.b_over_m_accel[0] - true["b_over_m"]) / true["b_over_m"]
        rows.append((case, "b_over_m from int16 mG accelerations", err, WIND_B_OVER_M if wind else ACCEL_B_OVER_M))
        rows.append((case, "fit time [s]", fit_s, FIT_S))
        if not wind:
            gcs("fit", str(d / "excitation.tlog"), "--mass", "0.6", "--arm-length", str(truth.arm_length_m),
                "--out", str(d / "identified.toml"))
            print(gcs("replay", str(d / "excitation.tlog"), "--params", str(d / "identified.toml")).strip())
    print("\n| case | quantity | error (relative; absolute for (Ixx - Iyy)/Izz, true 0) | target | met |")
    print("|---|---|---|---|---|")
    for case, name, err, target in rows:
        print(f"| {case} | {name} | {err:.2e} | {target:g} | {'yes' if err <= target else 'NO'} |")
    return 0 if all(e <= t for _, _, e, t in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
