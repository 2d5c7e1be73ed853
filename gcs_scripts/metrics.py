"""Tracking metrics of the paper (docs/model.md section 8, paper Tables 7 and 8).

e(t_k) = |p_ref(t_k) - p(t_k)| (m) over the frames t_0..t_K; RMS = sqrt(mean e^2), max and final e.
Attitude maxima are of |roll|, |pitch|, |yaw| (Z-Y-X, ENU/FLU), in degrees as the paper gives them.
"""
from __future__ import annotations

import numpy as np


def position_error_m(pos_enu_m, reference_enu_m) -> np.ndarray:
    """e(t_k), m: Euclidean distance of the flown position from the reference; (..., K+1, 3) -> (..., K+1)."""
    return np.linalg.norm(np.asarray(pos_enu_m) - np.asarray(reference_enu_m), axis=-1)


def tracking_metrics(pos_enu_m, reference_enu_m) -> dict[str, float]:
    """{"rms_m", "max_m", "final_m"} of one flight ((K+1, 3) arrays); for a batch use `batch_metrics`."""
    return {k: float(v) for k, v in batch_metrics(pos_enu_m, reference_enu_m).items()}


def batch_metrics(pos_enu_m, reference_enu_m) -> dict[str, np.ndarray]:
    """Tracking metrics over the last-but-one axis: (..., K+1, 3) -> each (...)."""
    e = position_error_m(pos_enu_m, reference_enu_m)
    return {"rms_m": np.sqrt(np.mean(e * e, axis=-1)), "max_m": e.max(axis=-1), "final_m": e[..., -1]}


def attitude_maxima_deg(euler_rad) -> dict[str, float]:
    """{"max_roll_deg", "max_pitch_deg", "max_yaw_deg"}: the largest |angle| of a (K+1, 3) history."""
    peak = np.degrees(np.abs(np.asarray(euler_rad)).max(axis=0))
    return {"max_roll_deg": float(peak[0]), "max_pitch_deg": float(peak[1]), "max_yaw_deg": float(peak[2])}


def tilt_deg(quat_wxyz):
    """Angle between body z and world z, deg, of (..., 4, ...) quaternions ENU/FLU along axis -2
    of a (K + 1, 4[, N]) history: acos(1 - 2 (x^2 + y^2))."""
    q = np.asarray(quat_wxyz)
    x, y = q[:, 1], q[:, 2]
    return np.degrees(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)))


def clamping(wanted_v, vmin_v: float, vmax_v: float) -> dict[str, np.ndarray]:
    """{"spinup_frames", "clamped_frames"} of (K, 4[, N]) wanted voltages: the spin-up runs until the
    first frame asking nothing outside [Vmin, Vmax]; the clamped frames are those after it that do."""
    outside = np.any((np.asarray(wanted_v) < vmin_v) | (np.asarray(wanted_v) > vmax_v), axis=1)
    spinup = np.argmin(outside, axis=0) if len(outside) else np.zeros(outside.shape[1:], dtype=int)
    after = np.arange(len(outside)).reshape(-1, *([1] * (outside.ndim - 1))) >= spinup
    return {"spinup_frames": spinup, "clamped_frames": np.sum(outside & after, axis=0)}


def landing(t_s, pos_enu_m, vel_enu_mps, land_start_s: float) -> dict[str, np.ndarray]:
    """Of (K + 1, 3[, N]) histories: the downward speed at the first frame touching the ground
    (z < 0) after land_start_s, m/s, and the highest z after that touchdown (a bounce), m."""
    t, p, v = np.asarray(t_s), np.asarray(pos_enu_m), np.asarray(vel_enu_mps)
    column = (-1, *([1] * (p.ndim - 2)))
    touching = (p[:, 2] < 0.0) & (t >= land_start_s).reshape(column)
    first = np.where(np.any(touching, axis=0), np.argmax(touching, axis=0), len(t) - 1)
    speed = -np.take_along_axis(v[:, 2], np.reshape(first, (1, *np.shape(first))), axis=0)[0]
    bounce = np.max(np.where(np.arange(len(t)).reshape(column) >= first, p[:, 2], -np.inf), axis=0)
    return {"touchdown_mps": speed, "bounce_m": bounce}
