"""From the fitted groups to the physical parameters, the printed table, the residual figures and
the TOML file the SITL loads with --params (docs/identification.md section 4).

Motion fixes the groups only: scaling m, b, d, Ixx, Iyy, Izz and Jr together, or l against the
inertias, leaves every trajectory unchanged. With the mass m [kg] and the arm length l [m] the
user measured: b = (b/m) m, Ixx = l b / (l b / Ixx), Iyy likewise, Izz from both coupling groups
(Iyy - (Iyy - Izz)/Ixx Ixx and Ixx + (Izz - Ixx)/Iyy Iyy, weighted), Jr from Jr/Ixx and Jr/Iyy
(weighted), d = (d/Izz) Izz. Intervals are propagated to first order.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vehicle import Params, load_params

from .fit import Estimate

KEYS = {"mass_kg": "mass", "thrust_coeff_b": "b", "ixx_kgm2": "Ixx", "iyy_kgm2": "Iyy", "izz_kgm2": "Izz",
        "rotor_inertia_kgm2": "Jr", "drag_coeff_d": "d", "motor_am2_per_rad": "Am2", "motor_bm_radps2_per_v": "Bm"}
"""Airframe keys written from the identification, with their symbols."""


@dataclass(frozen=True)
class Identified:
    groups: dict          # name -> (value, 95 % half-interval): the groups motion determines
    physical: dict        # airframe key -> (value, 95 % half-interval)
    b_over_m_accel: tuple[float, float]
    frames: int
    dt_s: float


def _weighted(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    wa, wb = 1.0 / max(a[1], 1e-300) ** 2, 1.0 / max(b[1], 1e-300) ** 2
    return (wa * a[0] + wb * b[0]) / (wa + wb), (wa + wb) ** -0.5


def physical(motor: Estimate, rotation: Estimate, thrust: Estimate, thrust_accel: Estimate,
             mass_kg: float, arm_length_m: float, frames: int, dt_s: float) -> Identified:
    """The physical airframe parameters from the groups, m and l given (module docstring)."""
    g = {n: (e[n], e.ci(n)) for e in (motor, rotation, thrust) for n in e.names}
    rel = lambda name: g[name][1] / abs(g[name][0])
    bm_, bm_rel = g["b_over_m"][0], rel("b_over_m")
    b = bm_ * mass_kg
    ixx, iyy = arm_length_m * b / g["lb_ixx"][0], arm_length_m * b / g["lb_iyy"][0]
    ixx_h, iyy_h = ixx * np.hypot(bm_rel, rel("lb_ixx")), iyy * np.hypot(bm_rel, rel("lb_iyy"))
    izz = _weighted((iyy - g["iyz_ixx"][0] * ixx, np.hypot(iyy_h, np.hypot(g["iyz_ixx"][1] * ixx, g["iyz_ixx"][0] * ixx_h))),
                    (ixx + g["izx_iyy"][0] * iyy, np.hypot(ixx_h, np.hypot(g["izx_iyy"][1] * iyy, g["izx_iyy"][0] * iyy_h))))
    jr = _weighted((g["jr_ixx"][0] * ixx, g["jr_ixx"][0] * ixx * np.hypot(rel("jr_ixx"), ixx_h / ixx)),
                   (g["jr_iyy"][0] * iyy, g["jr_iyy"][0] * iyy * np.hypot(rel("jr_iyy"), iyy_h / iyy)))
    d = g["d_izz"][0] * izz[0]
    phys = {"mass_kg": (mass_kg, 0.0), "thrust_coeff_b": (b, b * bm_rel), "ixx_kgm2": (ixx, ixx_h),
            "iyy_kgm2": (iyy, iyy_h), "izz_kgm2": izz, "rotor_inertia_kgm2": jr,
            "drag_coeff_d": (d, d * np.hypot(rel("d_izz"), izz[1] / izz[0])),
            "motor_am2_per_rad": g["am2"], "motor_bm_radps2_per_v": g["bm"]}
    return Identified(g, {k: tuple(map(float, v)) for k, v in phys.items()},
                      (thrust_accel["b_over_m"], thrust_accel.ci("b_over_m")), frames, dt_s)


def params_of(ident: Identified, base: Params, arm_length_m: float) -> Params:
    """base with the identified airframe and the log's frame dt."""
    a = dataclasses.replace(base.airframe, arm_length_m=arm_length_m, **{k: v for k, (v, _) in ident.physical.items()})
    return dataclasses.replace(base, airframe=a, integration=dataclasses.replace(base.integration, dt_s=ident.dt_s,
                                                                                  h_s=min(base.integration.h_s, ident.dt_s)))


def write_toml(path: Path, ident: Identified, params: Params, source: str) -> Params:
    """Write params' [airframe] and [integration] (the rest keeps the defaults), the intervals as
    comments; read it back with vehicle.load_params and return what it loads."""
    lines = [f"# Identified from {source} ({ident.frames} frames of {ident.dt_s * 1e3:g} ms) by "
             "python -m gcs_scripts identify fit.", "# Load with: python -m sitl --params THIS_FILE", "", "[airframe]"]
    for f in dataclasses.fields(params.airframe):
        v = getattr(params.airframe, f.name)
        text = f'"{v}"' if isinstance(v, str) else repr(float(v))
        note = ""
        if f.name in ident.physical:
            h = ident.physical[f.name][1]
            note = "  # given" if f.name == "mass_kg" else f"  # identified, 95 % +-{h:.3g}"
        elif f.name == "arm_length_m":
            note = "  # given"
        lines.append(f"{f.name} = {text}{note}")
    i = params.integration
    lines += ["", "[integration]", f"dt_s = {i.dt_s!r}", f"h_s = {i.h_s!r}", f'attitude = "{i.attitude}"', ""]
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text("\n".join(lines))
    return load_params(path)


def table(ident: Identified, truth: Params | None = None) -> str:
    """The groups and the physical parameters with their 95 % half-intervals, as Markdown."""
    out = ["| group | value | 95 % +- |", "|---|---|---|"]
    out += [f"| {n} | {v:.10g} | {h:.2g} |" for n, (v, h) in ident.groups.items()]
    v, h = ident.b_over_m_accel
    out += [f"| b_over_m (accelerations alone) | {v:.10g} | {h:.2g} |", "", "| parameter | value | 95 % +- |",
            "|---|---|---|"]
    out += [f"| {KEYS[k]} ({k}) | {v:.10g} | {h:.2g} |" for k, (v, h) in ident.physical.items()]
    return "\n".join(out)


def figures(out_dir: Path, estimates: dict, t_s: np.ndarray) -> list[Path]:
    """One figure per fit: its residuals (model - log) over time, per output."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out_dir.mkdir(parents=True, exist_ok=True)
    units = {"motor": ("rad/s", ("W1", "W2", "W3", "W4")), "rotation": ("rad/s", ("p", "q", "r")),
             "thrust": ("m/s", ("vx", "vy", "vz")), "thrust_accel": ("m/s^2", ("fx", "fy", "fz"))}
    paths = []
    for name, est in estimates.items():
        unit, labels = units[name]
        fig, ax = plt.subplots(figsize=(8, 3.2))
        for row, label in zip(est.residuals, labels):
            ax.plot(t_s, row, ".", ms=1, label=label)
        ax.set(xlabel="t [s]", ylabel=f"model - log [{unit}]", title=f"{name}: one-frame residuals, RMS {est.rms:.3g}")
        ax.legend(markerscale=8, fontsize=7, ncol=4)
        fig.tight_layout()
        paths.append(out_dir / f"residuals_{name}.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths
