"""PNG figures like the paper's (Figures 3-8), drawn with matplotlib's Agg backend (no display).

Each function writes one file and returns its path. `runs` maps a label ("no wind", "wind") to a
flight.History; positions are ENU in m, angles in degrees, rotor speeds in rad/s, voltages in V.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)
import numpy as np  # noqa: E402


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def path_3d(path: Path, title: str, reference_enu_m, runs: dict) -> Path:
    """3D path of each run next to the reference."""
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    if reference_enu_m is not None:
        ax.plot(*np.asarray(reference_enu_m).T, "k--", label="reference")
    for label, h in runs.items():
        ax.plot(*h.pos_enu_m.T, label=label)
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.set_title(title)
    ax.legend()
    return _save(fig, path)


def positions(path: Path, title: str, reference_enu_m, runs: dict) -> Path:
    """x, y, z against time for each run and the reference."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, "xyz")):
        for label, h in runs.items():
            ax.plot(h.t_s, h.pos_enu_m[:, i], label=label)
        if reference_enu_m is not None:
            t = next(iter(runs.values())).t_s
            ax.plot(t, np.asarray(reference_enu_m)[:, i], "k--", label="reference")
        ax.set_ylabel(f"{name} [m]")
        ax.grid(True)
    axes[0].set_title(title)
    axes[0].legend()
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def wind_force(path: Path, title: str, t_s, force_enu_n) -> Path:
    """The wind force, N, ENU, against time."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, name in enumerate("xyz"):
        ax.plot(t_s, np.asarray(force_enu_n)[:, i], label=f"F_w{name}")
    ax.set_xlabel("t [s]"), ax.set_ylabel("force [N]"), ax.set_title(title)
    ax.grid(True), ax.legend()
    return _save(fig, path)


def _panels(path: Path, title: str, t_s, series: np.ndarray, labels, unit: str) -> Path:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, label in enumerate(labels):
        ax.plot(t_s, series[:, i], label=label)
    ax.set_xlabel("t [s]"), ax.set_ylabel(unit), ax.set_title(title)
    ax.grid(True), ax.legend()
    return _save(fig, path)


def attitude(path: Path, title: str, h) -> Path:
    """Roll, pitch, yaw (Z-Y-X, ENU/FLU) in degrees."""
    return _panels(path, title, h.t_s, np.degrees(h.euler_rad), ("roll", "pitch", "yaw"), "angle [deg]")


def rotor_speeds(path: Path, title: str, h) -> Path:
    return _panels(path, title, h.t_s, h.rotor_radps, ("W1", "W2", "W3", "W4"), "rotor speed [rad/s]")


def voltages(path: Path, title: str, h) -> Path:
    """Voltages of each frame (step-wise: the zero-order hold)."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i in range(4):
        ax.step(h.t_s, h.volts_v[:, i], where="pre", label=f"V{i + 1}")
    ax.set_xlabel("t [s]"), ax.set_ylabel("voltage [V]"), ax.set_title(title)
    ax.grid(True), ax.legend()
    return _save(fig, path)


def histogram(path: Path, title: str, values, paper_value: float | None, xlabel: str) -> Path:
    """Distribution of a Monte Carlo metric, with the 5-95 % band and the paper's single value."""
    values = np.asarray(values)
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.hist(values, bins=40, color="tab:blue", alpha=0.8)
    lo, hi = np.percentile(values, (5, 95))
    ax.axvspan(lo, hi, color="tab:blue", alpha=0.1, label="5-95 %")
    if paper_value is not None:
        ax.axvline(paper_value, color="tab:red", label=f"paper {paper_value:.2f}")
    ax.set_xlabel(xlabel), ax.set_ylabel("seeds"), ax.set_title(title)
    ax.legend()
    return _save(fig, path)
