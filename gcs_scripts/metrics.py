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
