"""The metrics of a batch of flights, one value per flight (docs/campaigns.md section 3),
gathered frame by frame as the batch flies (nothing of the trajectories is kept but e(t_k)).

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

Every operation is elementwise over the batch, and the RMS is reduced over a flight's own
contiguous row, so a flight's metrics are the same bits whatever batch it was flown in.
"""
from __future__ import annotations

import numpy as np

from .. import metrics as tracking
from .spec import Spec


class Running:
    """The metrics of n flights, fed one frame at a time (`add`), read at the end (`result`)."""

    def __init__(self, spec: Spec, reference_enu_m: np.ndarray, n: int, dt_s: float, drag_coeff_d: float,
                 tilt_frames: int | None = None):
        self.spec, self.ref, self.dt_s, self.d = spec, reference_enu_m, dt_s, drag_coeff_d
        self.tilt_frames = tilt_frames
        self.error_m = np.empty((len(reference_enu_m), n))
        self.k = 0
        self.min_z = np.full(n, np.inf)
        self.min_cos_tilt = np.ones(n)
        self.shaft = np.zeros(n)          # sum of sum_i W_i^3 over the frames before the last added
        self.pending = np.zeros(n)        # sum_i W_i^3 of the last frame added

    def add(self, pos_enu_m, quat_wxyz, rotor_radps) -> None:
        """Frame k's state (components of (n,) arrays: position m ENU, quaternion ENU/FLU, rotor
        speeds rad/s), k = 0, 1, ... in order."""
        with np.errstate(all="ignore"):  # a diverging member turns non-finite: it counts as crashed
            self.error_m[self.k] = tracking.position_error_m(np.stack(pos_enu_m, axis=-1), self.ref[self.k])
            np.minimum(self.min_z, pos_enu_m[2], out=self.min_z)
            if self.tilt_frames is None or self.k < self.tilt_frames:
                x, y = quat_wxyz[1], quat_wxyz[2]
                np.minimum(self.min_cos_tilt, 1.0 - 2.0 * (x * x + y * y), out=self.min_cos_tilt)
            self.shaft += self.pending
            self.pending = sum(w * w * w for w in rotor_radps)
        self.k += 1

    def add_history(self, pos_enu_m, quat_wxyz, rotor_radps) -> None:
        """Every frame of (K' + 1, 3 | 4 | 4, n) histories."""
        for k in range(len(pos_enu_m)):
            self.add(pos_enu_m[k], quat_wxyz[k], rotor_radps[k])

    def result(self, errors: list[str]) -> dict[str, np.ndarray]:
        """{metric: (n,)} of the frames added; errors: each flight's controller error ('' for none)."""
        s = self.spec
        with np.errstate(all="ignore"):
            e = np.ascontiguousarray(self.error_m[:self.k].T)                    # (n, K' + 1)
            out = {"rms_m": np.sqrt(np.mean(e * e, axis=1)), "max_m": e.max(axis=1), "final_m": e[:, -1],
                   "min_alt_m": self.min_z.copy(),
                   "peak_tilt_deg": np.degrees(np.arccos(np.clip(self.min_cos_tilt, -1.0, 1.0))),
                   "energy_j": self.d * self.shaft * self.dt_s}
            finite = np.all(np.isfinite(e), axis=1) & np.isfinite(out["min_alt_m"]) & np.isfinite(out["peak_tilt_deg"])
            out["crashed"] = (~finite | (np.asarray(errors) != "") | (out["min_alt_m"] < -s.crash_depth_m)
                              | (out["peak_tilt_deg"] > s.crash_tilt_deg) | (out["max_m"] > s.crash_error_m))
        out["error"] = np.array(errors, dtype=object)
        return out
