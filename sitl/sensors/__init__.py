"""Sensor models read from the true state of a vehicle.Simulation, for any profile that flies an
autopilot on them (the PX4 profile's HIL_SENSOR and HIL_GPS; defaults tuned to pass PX4's checks).

Each sensor is its own module with its parameters (noise as a density, so that the per-sample
standard deviation follows the sample period, and a constant bias) and a seeded numpy Generator
of its own, spawned from one seed: the same seed gives the same readings, and no global random
state is touched. Faults of the sensors (sitl/sensors/faults.py) act on the readings when the
suite is given a SensorFaults.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sitl.geo import Home
from vehicle import frames

from .accel import Accelerometer, AccelParams
from .baro import Barometer, BaroParams, BaroReading
from .faults import SensorFault, SensorFaultError, SensorFaults
from .gps import Gps, GpsParams, GpsReading
from .gyro import Gyroscope, GyroParams
from .mag import Magnetometer, MagParams


@dataclass(frozen=True)
class SensorParams:
    seed: int = 0
    accel: AccelParams = field(default_factory=AccelParams)
    gyro: GyroParams = field(default_factory=GyroParams)
    mag: MagParams = field(default_factory=MagParams)
    baro: BaroParams = field(default_factory=BaroParams)
    gps: GpsParams = field(default_factory=GpsParams)


@dataclass(frozen=True)
class ImuReading:
    """One HIL_SENSOR's worth: accelerometer, gyroscope, magnetometer and barometer (None: a sensor
    that sends nothing this frame, off or dropped by a fault)."""

    accel_mps2_frd: tuple[float, float, float] | None
    gyro_radps_frd: tuple[float, float, float] | None
    mag_ga_frd: tuple[float, float, float] | None
    baro: BaroReading | None


class SensorSuite:
    def __init__(self, params: SensorParams, home: Home, faults: SensorFaults | None = None):
        """faults: the sensor faults to apply (kept by reference: who set them may change them),
        restarted with the suite's seed."""
        self.params = params
        self.home = home
        self.faults = faults
        if faults is not None:
            faults.attach(params.seed)
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(params.seed).spawn(5)]
        self.accel = Accelerometer(params.accel, rngs[0])
        self.gyro = Gyroscope(params.gyro, rngs[1])
        self.mag = Magnetometer(params.mag, rngs[2])
        self.baro = Barometer(params.baro, rngs[3])
        self.gps = Gps(params.gps, home, rngs[4])

    def read_imu(self, sim) -> ImuReading:
        """The readings for the state of `sim` (a single-vehicle vehicle.Simulation), sampled once
        per frame of sim.params.integration.dt_s."""
        dt_s = sim.params.integration.dt_s
        faults = self.faults
        if not faults:
            return ImuReading(self.accel.sample_mps2_frd(sim.specific_force_flu, dt_s),
                              self.gyro.sample_radps_frd(sim.rates_radps_flu, dt_s),
                              self.mag.sample_ga_frd(sim.quat_wxyz_enu_flu, dt_s),
                              self.baro.sample(self.home.alt_m + sim.pos_enu_m[2], dt_s))
        t_s, scale, apply = sim.t_s, faults.noise_scale, faults.apply
        return ImuReading(
            apply("accel", t_s, dt_s, self.accel.sample_mps2_frd(sim.specific_force_flu, dt_s, scale("accel", t_s))),
            apply("gyro", t_s, dt_s, self.gyro.sample_radps_frd(sim.rates_radps_flu, dt_s, scale("gyro", t_s))),
            apply("mag", t_s, dt_s, self.mag.sample_ga_frd(sim.quat_wxyz_enu_flu, dt_s, scale("mag", t_s))),
            self.baro.sample(self.home.alt_m + sim.pos_enu_m[2], dt_s, scale("baro", t_s),
                             lambda pressure: apply("baro", t_s, dt_s, pressure)))

    def read_gps(self, sim, time_utc_us: int) -> GpsReading | None:
        """A GPS fix for the state of `sim`; call it once per GPS period (params.gps.rate_hz).
        None: no fix sent (the GPS off or dropped by a fault)."""
        pos, vel = frames.enu_to_ned(sim.pos_enu_m), frames.enu_to_ned(sim.vel_enu_mps)
        if not self.faults:
            return self.gps.sample(pos, vel, time_utc_us)
        t_s = sim.t_s
        d_pos, d_vel = self.faults.gps_shift(t_s)
        fix = self.gps.sample(tuple(a + b for a, b in zip(pos, d_pos)), tuple(a + b for a, b in zip(vel, d_vel)),
                              time_utc_us)
        return self.faults.apply("gps", t_s, self.gps.period_s, fix)


__all__ = ["AccelParams", "BaroParams", "BaroReading", "GpsParams", "GpsReading", "GyroParams", "ImuReading",
           "MagParams", "SensorFault", "SensorFaultError", "SensorFaults", "SensorParams", "SensorSuite"]
