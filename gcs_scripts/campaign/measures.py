"""The metrics of a batch of flights, one value per flight (docs/campaigns.md section 3).

- rms_m, max_m, final_m: the paper's tracking error e(t_k) = |p_ref(t_k) - p(t_k)|, m, over the
  frames flown (gcs_scripts.metrics);
- min_alt_m: the lowest z (ENU up) of the centre of mass, m;
- peak_tilt_deg: the largest angle between body z and world z, deg (before the motors stop, on a
  take-off);
- energy_j: the rotors' shaft work against their drag torque, sum over frames and rotors of
  d W_i(t_k)^3 dt, J (the mechanical power the motors deliver in steady state);
- crashed: the flight failed: a non-finite state, the controller stopped it (`error`), the vehicle
  went below the ground by more than crash_depth_m (the ground off, or a hard impact with it on),
  tilted past crash_tilt_deg, or strayed farther than crash_error_m from the reference.

Each reduction runs over a flight's own contiguous row, so a flight's metrics are the same bits
whatever batch it was flown in.
"""
from __future__ import annotations

import numpy as np

from .. import metrics as tracking
from .spec import Spec


def batch_measures(spec: Spec, reference_enu_m: np.ndarray, pos_enu_m: np.ndarray, quat_wxyz: np.ndarray,
                   rotor_radps: np.ndarray, dt_s: float, drag_coeff_d: float, errors: list[str],
                   tilt_frames: int | None = None) -> dict[str, np.ndarray]:
    """{metric: (N,)} of histories (K' + 1, 3 | 4 | 4, N) flown against reference_enu_m (K + 1, 3);
    errors: each flight's controller error ('' for none); tilt_frames: the frames counted in the tilt."""
    k = len(pos_enu_m)
    with np.errstate(all="ignore"):
        pos = np.ascontiguousarray(np.transpose(pos_enu_m, (2, 0, 1)))               # (N, K' + 1, 3)
        e = tracking.position_error_m(pos, reference_enu_m[:k])                       # (N, K' + 1)
        tilt = tracking.tilt_deg(quat_wxyz[:tilt_frames])                            # (K'', N)
        w = np.ascontiguousarray(np.transpose(rotor_radps[:-1], (2, 0, 1)))            # (N, K', 4)
        shaft_w = drag_coeff_d * (w * w * w).sum(axis=-1)
        out = {"rms_m": np.sqrt(np.mean(e * e, axis=1)), "max_m": e.max(axis=1), "final_m": e[:, -1],
               "min_alt_m": pos[:, :, 2].min(axis=1), "peak_tilt_deg": tilt.max(axis=0),
               "energy_j": shaft_w.sum(axis=1) * dt_s}
        finite = np.all(np.isfinite(pos), axis=(1, 2)) & np.all(np.isfinite(tilt), axis=0)
        out["crashed"] = (~finite | (np.asarray(errors) != "") | (out["min_alt_m"] < -spec.crash_depth_m)
                          | (out["peak_tilt_deg"] > spec.crash_tilt_deg) | (out["max_m"] > spec.crash_error_m))
    return out
