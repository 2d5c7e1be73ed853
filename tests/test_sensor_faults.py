"""Faults of the sensors (sitl/sensors/faults.py): their shapes against the same suite without
them (same seed, same draws): stuck is constant, a bias steps by its amount, noise times f scales
each draw by f (variance by f^2), a delay shifts by N samples, drop-outs are deterministic per
seed; the GPS's loss, degradation, jump and drift; the magnetometer's interference, the
barometer's drift; HIL_SENSOR leaves a sensor that is off out of fields_updated; bad faults refused."""
import dataclasses
import math

import numpy as np
import pytest

from sitl.geo import Home
from sitl.profiles.px4 import messages
from sitl.sensors import MagParams, SensorFault, SensorFaultError, SensorFaults, SensorParams, SensorSuite
from sitl.sensors.baro import isa_altitude_m
from vehicle import Params, Simulation

P = Params().replace("integration", dt_s=0.004, h_s=0.004)


def _readings(faults, frames=200, seed=3, what="imu", params=SensorParams()):
    """The suite's readings of a vehicle at rest, one per frame (GPS: one per frame too)."""
    sim = Simulation(P)
    suite = SensorSuite(dataclasses.replace(params, seed=seed), Home(), SensorFaults(faults, seed) if faults else None)
    out = []
    for _ in range(frames):
        out.append(suite.read_imu(sim) if what == "imu" else suite.read_gps(sim, 0))
        sim.step((0.0,) * 4)
    return out


PLAIN = _readings([])
T = [k * 0.004 for k in range(200)]


def _window(start, end):
    return [start <= t < end for t in T]


def test_stuck_repeats_the_last_reading_before_the_fault():
    got = _readings([SensorFault("gyro", "stuck", 0.2, 0.5)])
    held = PLAIN[49].gyro_radps_frd
    for k, on in enumerate(_window(0.2, 0.5)):
        assert (got[k].gyro_radps_frd == held) if on else (got[k].gyro_radps_frd == PLAIN[k].gyro_radps_frd)


def test_a_bias_steps_the_reading_by_its_amount_in_its_window():
    bias = (0.5, -0.25, 1.0)
    got = _readings([SensorFault("accel", "bias", 0.2, 0.5, bias)])
    for k, on in enumerate(_window(0.2, 0.5)):
        diff = np.subtract(got[k].accel_mps2_frd, PLAIN[k].accel_mps2_frd)
        assert np.allclose(diff, bias if on else 0.0, atol=1e-12)


def test_noise_times_f_scales_every_draw_by_f_and_the_variance_by_f_squared():
    got = _readings([SensorFault("mag", "noise", 0.0, None, (3.0,))], frames=200)
    truth = np.array([r.mag_ga_frd for r in _readings([], params=SensorParams(mag=MagParams(noise_density_ga_rthz=0.0)))])
    plain = np.array([r.mag_ga_frd for r in PLAIN]) - truth
    faulted = np.array([r.mag_ga_frd for r in got]) - truth
    assert np.allclose(faulted, 3.0 * plain, atol=1e-12)
    assert np.var(faulted) / np.var(plain) == pytest.approx(9.0, rel=1e-9)


def test_a_delay_shifts_the_readings_by_n_sample_periods():
    got = _readings([SensorFault("baro", "delay", 0.2, 0.6, (0.04,))])   # 10 frames of 4 ms
    for k, on in enumerate(_window(0.2, 0.6)):
        assert got[k].baro.pressure_hpa == (PLAIN[k - 10] if on else PLAIN[k]).baro.pressure_hpa


def test_drop_outs_are_deterministic_per_seed_at_their_rate():
    fault = [SensorFault("accel", "intermittent", 0.0, None, (0.3,))]
    a, b, c = (_readings(fault, 1000, seed) for seed in (1, 1, 2))
    drops = [[r.accel_mps2_frd is None for r in x] for x in (a, b, c)]
    assert drops[0] == drops[1] and drops[0] != drops[2]
    assert sum(drops[0]) / 1000 == pytest.approx(0.3, abs=0.05)


def test_off_leaves_the_sensor_out_of_hil_sensor():
    got = _readings([SensorFault("mag", "off", 0.0), SensorFault("baro", "off", 0.0)], frames=1)[0]
    msg = messages.hil_sensor(got, 0)
    assert msg.fields_updated == messages.ACCEL_BITS | messages.GYRO_BITS
    assert (msg.xmag, msg.abs_pressure) == (0.0, 0.0)


def test_mag_interference_adds_a_body_fixed_field_and_baro_drift_moves_the_altitude_read():
    got = _readings([SensorFault("mag", "interference", 0.1, None, (0.1, 0.0, -0.2)),
                     SensorFault("baro", "drift", 0.2, None, (0.5,))])
    assert np.allclose(np.subtract(got[150].mag_ga_frd, PLAIN[150].mag_ga_frd), (0.1, 0.0, -0.2), atol=1e-12)
    for k in (60, 150, 199):
        drift = got[k].baro.pressure_alt_m - PLAIN[k].baro.pressure_alt_m
        assert drift == pytest.approx(0.5 * (T[k] - 0.2), abs=1e-6)
    assert got[10].baro == PLAIN[10].baro


def test_gps_lost_degraded_jump_and_drift():
    plain = _readings([], 100, what="gps")
    lost = _readings([SensorFault("gps", "lost", 0.1, 0.2)], 100, what="gps")
    assert [r.fix_type for r in lost[24:51]] == [3] + [1] * 25 + [3] and lost[30].satellites == 0
    degraded = _readings([SensorFault("gps", "degraded", 0.0, None, (4, 5.0, 8.0))], 10, what="gps")
    assert (degraded[5].satellites, degraded[5].eph_m, degraded[5].epv_m, degraded[5].fix_type) == (4, 5.0, 8.0, 2)
    jump = _readings([SensorFault("gps", "jump", 0.2, None, (10.0, 0.0, -2.0))], 100, what="gps")
    north_m = math.radians(jump[80].lat_deg - plain[80].lat_deg) * 6371000.0
    assert north_m == pytest.approx(10.0, rel=0.01) and jump[80].alt_amsl_m - plain[80].alt_amsl_m == pytest.approx(2.0)
    drift = _readings([SensorFault("gps", "drift", 0.0, None, (0.0, 1.0, 0.0))], 100, what="gps")
    east = [math.radians(d.lon_deg - p.lon_deg) * 6371000.0 * math.cos(math.radians(p.lat_deg))
            for d, p in zip(drift, plain)]
    assert east[99] == pytest.approx(99 * 0.004, rel=0.01) and east[50] == pytest.approx(50 * 0.004, rel=0.01)
    assert drift[50].vel_mps_ned[1] - plain[50].vel_mps_ned[1] == pytest.approx(1.0)


def test_the_gps_off_sends_no_fix_and_the_same_faults_give_the_same_readings():
    fault = [SensorFault("gps", "off", 0.1, 0.2)]
    got = _readings(fault, 100, what="gps")
    assert [r is None for r in got] == _window(0.1, 0.2)[:100]
    assert got == _readings(fault, 100, what="gps")


@pytest.mark.parametrize("fault, message", [
    (SensorFault("lidar", "off", 0.0), "unknown sensor 'lidar'"),
    (SensorFault("gps", "noise", 0.0, None, (2.0,)), "gps: unknown fault 'noise'"),
    (SensorFault("accel", "bias", 0.0, None, (1.0,)), "accel bias takes 3 finite values, got 1"),
    (SensorFault("gyro", "off", -1.0), "start -1.0 s must be a finite time >= 0"),
    (SensorFault("gyro", "off", 2.0, 1.0), "end 1.0 s must be after its start 2.0 s"),
    (SensorFault("accel", "intermittent", 0.0, None, (1.5,)), "drop probability 1.5 outside 0..1"),
])
def test_bad_sensor_faults_are_refused_and_change_nothing(fault, message):
    faults = SensorFaults([SensorFault("gyro", "stuck", 0.0)])
    with pytest.raises(SensorFaultError, match=message):
        faults.set([fault])
    assert faults.faults == (SensorFault("gyro", "stuck", 0.0),)
