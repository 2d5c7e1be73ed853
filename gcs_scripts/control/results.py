"""The metrics of a closed-loop flight, for one vehicle (floats) or a batch (arrays over N).

Tracking: the paper's RMS, max and final |p_ref - p| (gcs_scripts.metrics); the largest tilt; the
frames whose wanted voltages the vehicle had to clamp after the spin-up. Take-off also: RMS over
the hold, the touchdown speed and the highest point after touchdown.
"""
from __future__ import annotations

import numpy as np

from .. import metrics
from .flying import Flown
from .missions import HOLD_WINDOW_S, Mission, TAKEOFF


def flight_metrics(mission: Mission, flown: Flown) -> dict:
    """{"rms_m", "max_m", "final_m", "max_tilt_deg", "spinup_frames", "clamped_frames"[, take-off's]}."""
    k = len(flown.pos_enu_m)
    ref = mission.reference_enu_m[:k]
    e = np.linalg.norm(flown.pos_enu_m - ref.reshape(ref.shape + (1,) * (flown.pos_enu_m.ndim - 2)), axis=1)
    out = {"rms_m": np.sqrt(np.mean(e * e, axis=0)), "max_m": e.max(axis=0), "final_m": e[-1],
           "max_tilt_deg": metrics.tilt_deg(flown.quat_wxyz[:mission.motors_off_frame]).max(axis=0)}
    a = mission.params.airframe
    out.update(metrics.clamping(flown.wanted_v, a.vmin_v, a.vmax_v))
    if mission.name == "takeoff":
        t = mission.t_s[:k]
        hold = (t >= HOLD_WINDOW_S[0]) & (t <= HOLD_WINDOW_S[1])
        out["hold_rms_m"] = np.sqrt(np.mean(e[hold] ** 2, axis=0)) if hold.any() else np.full(e.shape[1:], np.nan)
        out.update(metrics.landing(t, flown.pos_enu_m, flown.vel_enu_mps, TAKEOFF.land_start_s))
    if flown.pos_enu_m.ndim == 2:
        return {name: float(v) if np.ndim(v) == 0 and not isinstance(v, (int, np.integer)) else v.item()
                for name, v in out.items()}
    return out
