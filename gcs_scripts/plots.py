"""PNG figures like the paper's (Figures 3-8), drawn with matplotlib's Agg backend (no display).

Each function writes one file and returns its path; its title is "CASE: QUANTITY" with CASE as
the caller names it ("line, wind"). `runs` maps a legend label ("flown, no wind") to a
flight.History; positions are world ENU (x east, y north, z up) in m, angles Z-Y-X ENU/FLU in
degrees, rotor speeds in rad/s, voltages in V, time in s. The reference, where there is one, is
drawn dashed on top of the flown paths, so that it stays visible where they coincide.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

ENU_LABELS = ("x east [m]", "y north [m]", "z up [m]")
REFERENCE_STYLE = dict(color="black", linestyle="--", linewidth=1.3, zorder=5, label="reference")
FLOWN_STYLE = dict(linewidth=2.5, alpha=0.8, zorder=2)
LINE_STYLES = ("-", "--", "-.", ":")
"""One line style per series of a time plot, so that series with equal values stay distinguishable."""
MIN_SPAN_FRACTION = 0.1
"""A 3D path's axes span at least this fraction of its largest span."""


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _limits_3d(ax, points_m: np.ndarray) -> None:
    """Limits around the points, each axis at least MIN_SPAN_FRACTION of the largest span (and
    1 mm), so that a nearly constant coordinate does not show as magnified rounding noise."""
    lo, hi = points_m.min(axis=0), points_m.max(axis=0)
    mid, span = (lo + hi) / 2, hi - lo
    half = 0.55 * np.maximum(span, max(MIN_SPAN_FRACTION * span.max(), 1e-3))
    ax.set_xlim(mid[0] - half[0], mid[0] + half[0])
    ax.set_ylim(mid[1] - half[1], mid[1] + half[1])
    ax.set_zlim(mid[2] - half[2], mid[2] + half[2])


def path_3d(path: Path, case: str, reference_enu_m, runs: dict) -> Path:
    """3D path of each run, the reference dashed on top."""
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    points = [h.pos_enu_m for h in runs.values()]
    for label, h in runs.items():
        ax.plot(*h.pos_enu_m.T, label=label, **FLOWN_STYLE)
    if reference_enu_m is not None:
        ax.plot(*np.asarray(reference_enu_m).T, **REFERENCE_STYLE)
        points.append(np.asarray(reference_enu_m))
    _limits_3d(ax, np.concatenate(points))
    ax.set_xlabel(ENU_LABELS[0]), ax.set_ylabel(ENU_LABELS[1]), ax.set_zlabel(ENU_LABELS[2])
    ax.set_title(f"{case}: path (ENU)")
    ax.legend()
    return _save(fig, path)


def positions(path: Path, case: str, reference_enu_m, runs: dict) -> Path:
    """x, y, z (ENU) against time for each run, the reference dashed on top."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for i, ax in enumerate(axes):
        for label, h in runs.items():
            ax.plot(h.t_s, h.pos_enu_m[:, i], label=label, **FLOWN_STYLE)
        if reference_enu_m is not None:
            t = next(iter(runs.values())).t_s
            ax.plot(t, np.asarray(reference_enu_m)[:, i], **REFERENCE_STYLE)
        ax.set_ylabel(ENU_LABELS[i])
        ax.grid(True)
    axes[0].set_title(f"{case}: position (ENU) against time")
    axes[0].legend()
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def errors(path: Path, case: str, reference_enu_m, runs: dict) -> Path:
    """The position error e(t) = |p_ref(t) - p(t)| of each run, m, on a log scale (open and closed
    loop differ by orders of magnitude); exact zeros are left out."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ref = np.asarray(reference_enu_m)
    for i, (label, h) in enumerate(runs.items()):
        e = np.linalg.norm(h.pos_enu_m - ref[:len(h.t_s)], axis=1)
        ax.plot(h.t_s, np.where(e > 0.0, e, np.nan), label=label, linestyle=LINE_STYLES[i % len(LINE_STYLES)])
    ax.set_yscale("log")
    ax.set_xlabel("t [s]"), ax.set_ylabel("|p_ref - p| [m], ENU"), ax.set_title(f"{case}: position error")
    ax.grid(True, which="both", alpha=0.4), ax.legend(fontsize="small")
    return _save(fig, path)


def wind_force(path: Path, case: str, t_s, force_enu_n) -> Path:
    """The wind force, N, ENU, against time."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, name in enumerate(("x east", "y north", "z up")):
        ax.plot(t_s, np.asarray(force_enu_n)[:, i], label=f"F_w {name}")
    ax.set_xlabel("t [s]"), ax.set_ylabel("wind force [N], ENU"), ax.set_title(f"{case}: wind force")
    ax.grid(True), ax.legend()
    return _save(fig, path)


def _series(path: Path, title: str, t_s, series: np.ndarray, labels, ylabel: str, held: bool = False) -> Path:
    """One line per column of series against t_s; held: column values are held over each frame
    (series[k] over t_s[k]..t_s[k + 1], len(t_s) = len(series) + 1)."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, label in enumerate(labels):
        style = dict(label=label, linestyle=LINE_STYLES[i % len(LINE_STYLES)])
        if held:
            ax.stairs(series[:, i], t_s, baseline=None, **style)
        else:
            ax.plot(t_s, series[:, i], **style)
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.set_xlabel("t [s]"), ax.set_ylabel(ylabel), ax.set_title(title)
    ax.grid(True), ax.legend()
    return _save(fig, path)


def attitude(path: Path, case: str, h) -> Path:
    """Roll, pitch, yaw (Z-Y-X, ENU/FLU) in degrees."""
    return _series(path, f"{case}: attitude", h.t_s, np.degrees(h.euler_rad), ("roll", "pitch", "yaw"),
                   "angle [deg], Z-Y-X ENU/FLU")


def rotor_speeds(path: Path, case: str, h) -> Path:
    return _series(path, f"{case}: rotor speeds", h.t_s, h.rotor_radps,
                   [f"W{i + 1}" for i in range(h.rotor_radps.shape[1])],
                   "rotor speed [rad/s]")


def voltages(path: Path, case: str, h) -> Path:
    """The voltages of each frame, held over it (the zero-order hold); row 0 (Vmin at t_0, before
    any frame) is left out."""
    return _series(path, f"{case}: motor voltages", h.t_s, h.volts_v[1:],
                   [f"V{i + 1}" for i in range(h.volts_v.shape[1])],
                   "motor voltage [V]", held=True)


def histogram(path: Path, title: str, values, paper_value: float | None, xlabel: str) -> Path:
    """Distribution of a Monte Carlo metric (counts of seeds), with the 5-95 % band and the
    paper's single value."""
    values = np.asarray(values)
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.hist(values, bins=40, color="tab:blue", alpha=0.8)
    lo, hi = np.percentile(values, (5, 95))
    ax.axvspan(lo, hi, color="tab:blue", alpha=0.1, label="5-95 % of the seeds")
    if paper_value is not None:
        ax.axvline(paper_value, color="tab:red", label=f"the paper's realisation, {paper_value:.2f}")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True, steps=[1, 2, 5, 10]))
    ax.set_xlabel(xlabel), ax.set_ylabel("seeds (count)"), ax.set_title(title)
    ax.legend()
    return _save(fig, path)
