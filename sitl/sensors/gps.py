"""GPS receiver: latitude, longitude, altitude, NED velocity, accuracy, fix, satellites, UTC time.

Position: the true NED position plus a first-order Gauss-Markov error on each axis (stationary
standard deviation and correlation time as parameters), projected onto latitude and longitude
around the home position by PX4's azimuthal-equidistant projection (sitl.geo). jMAVSim's GPS
error is of the same kind and about 1 cm; the defaults, 2 cm horizontal and 3 cm vertical with a
30 s correlation time, stay near it: PX4 fuses GPS height, so a vertical error of decimetres
shows one for one as an error of PX4's altitude hold against the truth. Velocity: the true NED
velocity plus white noise. eph/epv are the constant accuracies reported to PX4 (jMAVSim's settled
values, 0.3 m and 0.4 m; EKF2 wants eph <= 3 m and epv <= 5 m before it uses GPS).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.geo import Home

from .noise import density_for_std, measure


@dataclass(frozen=True)
class GpsParams:
    rate_hz: float = 10.0
    pos_error_h_m: float = 0.02
    """Stationary standard deviation of the north and east position errors, m."""
    pos_error_v_m: float = 0.03
    """Stationary standard deviation of the down position error, m."""
    pos_error_tau_s: float = 30.0
    """Correlation time of the position errors, s."""
    vel_noise_density_mps_rthz: float = density_for_std(0.05, 0.1)
    """White noise density of each velocity component, m/s/sqrt(Hz) (0.0158: 0.05 m/s at 10 Hz)."""
    eph_m: float = 0.3
    epv_m: float = 0.4
    fix_type: int = 3
    """3: 3D fix."""
    satellites: int = 10


@dataclass(frozen=True)
class GpsReading:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_mps_ned: tuple[float, float, float]
    eph_m: float
    epv_m: float
    fix_type: int
    satellites: int
    time_utc_us: int

    @property
    def ground_speed_mps(self) -> float:
        return math.hypot(self.vel_mps_ned[0], self.vel_mps_ned[1])

    @property
    def course_deg(self) -> float:
        """Course over ground, degrees clockwise from north in [0, 360)."""
        return math.degrees(math.atan2(self.vel_mps_ned[1], self.vel_mps_ned[0])) % 360.0


class Gps:
    def __init__(self, params: GpsParams, home: Home, rng: np.random.Generator):
        """The position error starts drawn from its stationary distribution."""
        self.params = params
        self._home = home
        self._projection = home.projection
        self._rng = rng
        self._sigma_m_ned = np.array([params.pos_error_h_m, params.pos_error_h_m, params.pos_error_v_m])
        self._pos_error_m_ned = rng.normal(0.0, 1.0, 3) * self._sigma_m_ned

    @property
    def period_s(self) -> float:
        return 1.0 / self.params.rate_hz

    def sample(self, pos_m_ned, vel_mps_ned, time_utc_us: int) -> GpsReading:
        """One fix from the true position (m, NED from home) and velocity (m/s, NED); the position
        error advances by one GPS period."""
        p = self.params
        a = math.exp(-self.period_s / p.pos_error_tau_s)
        self._pos_error_m_ned = (a * self._pos_error_m_ned
                                 + self._sigma_m_ned * math.sqrt(1.0 - a * a) * self._rng.normal(0.0, 1.0, 3))
        north, east, down = (float(x + e) for x, e in zip(pos_m_ned, self._pos_error_m_ned))
        lat_deg, lon_deg = self._projection.reproject(north, east)
        vel = measure(self._rng, vel_mps_ned, (0.0, 0.0, 0.0), p.vel_noise_density_mps_rthz, self.period_s)
        return GpsReading(lat_deg, lon_deg, self._home.alt_m - down, vel, p.eph_m, p.epv_m,
                          p.fix_type, p.satellites, int(time_utc_us))
