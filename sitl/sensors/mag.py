"""Magnetometer: a fixed Earth field for the home position, rotated into the body, FRD, gauss.

The default field is the one jMAVSim uses at its (and our) default home, 47.397742 N 8.545594 E,
488 m: (0.21506, 0.01021, 0.42974) gauss in NED, a strength of 0.48 gauss and an inclination of
63.4 deg, as the World Magnetic Model gives there (PX4's EKF2 checks both against its own copy of
the WMM). A different home needs its own field (`field_ga_ned`), or PX4's checks fail.
The default noise is jMAVSim's, 0.005 gauss per 250 Hz sample.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle import frames

from .noise import density_for_std, measure

JMAVSIM_FIELD_GA_NED = (0.21506, 0.01021, 0.42974)


@dataclass(frozen=True)
class MagParams:
    field_ga_ned: tuple[float, float, float] = JMAVSIM_FIELD_GA_NED
    noise_density_ga_rthz: float = density_for_std(0.005, 0.004)
    """White noise density, gauss/sqrt(Hz) (0.000316: 0.005 gauss per sample at 250 Hz)."""
    bias_ga_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Magnetometer:
    def __init__(self, params: MagParams, rng: np.random.Generator):
        self.params = params
        self._rng = rng

    def sample_ga_frd(self, quat_wxyz_enu_flu, dt_s: float, noise_scale: float = 1.0) -> tuple[float, float, float]:
        """One reading for the attitude quaternion (w, x, y, z) body FLU -> world ENU, the white
        noise times noise_scale."""
        p = self.params
        q_ned_frd = frames.quat_enu_flu_to_ned_frd(quat_wxyz_enu_flu)
        field_frd = frames.quat_rotate_inverse(q_ned_frd, p.field_ga_ned)
        return measure(self._rng, field_frd, p.bias_ga_frd, p.noise_density_ga_rthz * noise_scale, dt_s)
