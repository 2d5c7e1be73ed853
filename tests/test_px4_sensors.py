"""Sensor models (sitl.sensors, flown by the PX4 profile): statistics (noise std per sample period, bias) against their
parameters, frames and units, and reproducibility from the seed."""
import math

import numpy as np
import pytest

from sitl.geo import Home
from sitl.sensors import AccelParams, BaroParams, GpsParams, GyroParams, MagParams, SensorParams, SensorSuite
from sitl.sensors.accel import Accelerometer
from sitl.sensors.baro import Barometer, isa_altitude_m, isa_pressure_hpa
from sitl.sensors.gps import Gps
from sitl.sensors.gyro import Gyroscope
from sitl.sensors.mag import Magnetometer
from vehicle import Params, Simulation, frames

N = 20000


def _rng(seed=1):
    return np.random.default_rng(seed)


def _stats(samples):
    a = np.array(samples)
    return a.mean(axis=0), a.std(axis=0)


@pytest.mark.parametrize("dt_s", [0.004, 0.01])
def test_accel_noise_std_follows_sample_period_and_bias(dt_s):
    params = AccelParams(noise_density_mps2_rthz=0.004, bias_mps2_frd=(0.1, -0.2, 0.3))
    acc = Accelerometer(params, _rng())
    mean, std = _stats([acc.sample_mps2_frd((1.0, 2.0, 9.81), dt_s) for _ in range(N)])
    expected_std = 0.004 / math.sqrt(dt_s)
    assert std == pytest.approx([expected_std] * 3, rel=0.03)
    # FLU (1, 2, 9.81) is FRD (1, -2, -9.81)
    assert mean == pytest.approx([1.1, -2.2, -9.51], abs=4 * expected_std / math.sqrt(N))


def test_gyro_noise_and_bias():
    params = GyroParams(noise_density_radps_rthz=0.001, bias_radps_frd=(0.01, 0.02, -0.03))
    gyro = Gyroscope(params, _rng())
    mean, std = _stats([gyro.sample_radps_frd((0.5, 0.25, -1.0), 0.004) for _ in range(N)])
    assert std == pytest.approx([0.001 / math.sqrt(0.004)] * 3, rel=0.03)
    assert mean == pytest.approx([0.51, -0.23, 0.97], abs=1e-3)


def test_default_imu_noise_is_jmavsims_and_far_above_px4_fifo_steps():
    assert AccelParams().noise_density_mps2_rthz / math.sqrt(0.004) == pytest.approx(0.05)
    assert GyroParams().noise_density_radps_rthz / math.sqrt(0.004) == pytest.approx(0.01)
    assert MagParams().noise_density_ga_rthz / math.sqrt(0.004) == pytest.approx(0.005)
    accel_fifo_step, gyro_fifo_step = 9.80665 / 2048, math.radians(2000 / 32768)
    assert 0.05 > 5 * accel_fifo_step and 0.01 > 5 * gyro_fifo_step


def test_mag_field_rotated_into_body_frd():
    field_ned = (0.2, 0.01, 0.43)
    mag = Magnetometer(MagParams(field_ga_ned=field_ned, noise_density_ga_rthz=0.0005,
                                 bias_ga_frd=(0.01, 0.0, -0.01)), _rng())
    # ENU yaw 0 is NED heading 90 deg (facing east): body forward = east, right = south
    q_east = frames.euler_to_quat(0.0, 0.0, 0.0)
    mean, std = _stats([mag.sample_ga_frd(q_east, 0.004) for _ in range(N)])
    assert mean == pytest.approx([0.01 + 0.01, -0.2, 0.43 - 0.01], abs=1e-3)
    assert std == pytest.approx([0.0005 / math.sqrt(0.004)] * 3, rel=0.03)
    # facing north (ENU yaw 90 deg) the body reads the NED field itself
    q_north = frames.euler_to_quat(0.0, 0.0, math.pi / 2)
    quiet = Magnetometer(MagParams(field_ga_ned=field_ned, noise_density_ga_rthz=0.0), _rng())
    assert quiet.sample_ga_frd(q_north, 0.004) == pytest.approx(field_ned, abs=1e-12)


def test_isa_pressure_and_its_inverse():
    assert isa_pressure_hpa(0.0) == pytest.approx(1013.25)
    assert isa_pressure_hpa(1000.0) == pytest.approx(898.746, abs=0.01)  # ISA table (ISO 2533)
    assert isa_pressure_hpa(11000.0) == pytest.approx(226.32, abs=0.01)
    for alt in (-100.0, 0.0, 488.0, 2500.0):
        assert isa_altitude_m(isa_pressure_hpa(alt)) == pytest.approx(alt, abs=1e-6)
    # a runaway vehicle reads the edge of the troposphere, never a complex number
    assert isa_pressure_hpa(1e6) == pytest.approx(isa_pressure_hpa(11000.0))
    assert isinstance(isa_altitude_m(-5.0), float)


def test_baro_noise_bias_and_temperature():
    baro = Barometer(BaroParams(noise_density_hpa_rthz=0.001, bias_hpa=0.5), _rng())
    readings = [baro.sample(488.0, 0.004) for _ in range(N)]
    mean, std = _stats([r.pressure_hpa for r in readings])
    assert std == pytest.approx(0.001 / math.sqrt(0.004), rel=0.03)
    assert mean == pytest.approx(isa_pressure_hpa(488.0) + 0.5, abs=1e-3)
    r = readings[0]
    assert r.pressure_alt_m == pytest.approx(isa_altitude_m(r.pressure_hpa))
    assert r.temperature_degc == pytest.approx(15.0 - 0.0065 * 488.0)


def test_gps_units_errors_and_time():
    home = Home()
    params = GpsParams(pos_error_h_m=0.5, pos_error_v_m=1.0, pos_error_tau_s=2.0, vel_noise_density_mps_rthz=0.02)
    fixes = [Gps(params, home, _rng(seed)).sample((10.0, -5.0, -2.0), (1.0, 2.0, -0.5), 1_700_000_000_000_000)
             for seed in range(4000)]
    north_east = np.array([home.projection.project(f.lat_deg, f.lon_deg) for f in fixes])
    mean, std = north_east.mean(axis=0), north_east.std(axis=0)
    assert mean == pytest.approx([10.0, -5.0], abs=0.05)
    assert std == pytest.approx([0.5, 0.5], rel=0.05)
    alt = np.array([f.alt_amsl_m for f in fixes])
    assert alt.mean() == pytest.approx(home.alt_m + 2.0, abs=0.1)
    assert alt.std() == pytest.approx(1.0, rel=0.05)
    vel_mean, vel_std = _stats([f.vel_mps_ned for f in fixes])
    assert vel_mean == pytest.approx([1.0, 2.0, -0.5], abs=0.01)
    assert vel_std == pytest.approx([0.02 / math.sqrt(0.1)] * 3, rel=0.05)
    f = fixes[0]
    assert (f.fix_type, f.satellites, f.eph_m, f.epv_m, f.time_utc_us) == (3, 10, 0.3, 0.4, 1_700_000_000_000_000)
    assert f.course_deg == pytest.approx(math.degrees(math.atan2(f.vel_mps_ned[1], f.vel_mps_ned[0])))


def test_gps_position_error_is_gauss_markov_with_its_correlation_time():
    params = GpsParams(pos_error_h_m=1.0, pos_error_tau_s=1.0)
    gps = Gps(params, Home(), _rng())
    north = np.array([gps.sample((0.0, 0.0, 0.0), (0, 0, 0), 0).lat_deg for _ in range(N)])
    north = (north - Home().lat_deg) * math.radians(1) * 6371000.0
    lag1 = np.corrcoef(north[:-1], north[1:])[0, 1]
    assert lag1 == pytest.approx(math.exp(-0.1 / 1.0), abs=0.02)
    assert north.std() == pytest.approx(1.0, rel=0.1)


def _sim():
    p = Params().replace("airframe", frame="x").replace("integration", dt_s=0.004, h_s=0.004)
    return Simulation(p)


def test_suite_at_rest_reads_gravity_up_and_is_reproducible():
    sim = _sim()
    readings = [SensorSuite(SensorParams(seed=7), Home()).read_imu(sim) for _ in range(2)]
    assert readings[0] == readings[1]
    other = SensorSuite(SensorParams(seed=8), Home()).read_imu(sim)
    assert other != readings[0]
    suite = SensorSuite(SensorParams(), Home())
    mean, _ = _stats([suite.read_imu(sim).accel_mps2_frd for _ in range(2000)])
    assert mean == pytest.approx([0.0, 0.0, -9.81], abs=0.01)
