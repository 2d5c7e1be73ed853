"""The PX4 profile against a fake PX4 client (no PX4 needed): the TCP link, PX4's lock-step rule,
the messages and their units, resets, bad input and the ground-station link.

Every test starts `python -m sitl --px4` itself on free loopback ports (`--px4-port 0`,
`--listen udp:127.0.0.1:0`, never 4560) and always stops it.
"""
from __future__ import annotations

import math
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from support.processes import ROOT
from support.profiles import Px4Sitl, running
from support.px4 import FakePx4

DT_US = 4000
HOME_LAT_E7, HOME_LON_E7, HOME_ALT_MM = 473977420, 85455940, 488000


def _sensors(msgs):
    return [m for m in msgs if m.get_type() == "HIL_SENSOR"]


def test_sensor_stream_starts_without_input_with_increasing_time_and_all_fields(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        msgs = px4.collect(300)
        px4.close()
    sensors = _sensors(msgs)
    assert len(sensors) == 300
    times = [m.time_usec for m in sensors]
    assert times[0] > 0 and times == list(range(times[0], times[0] + 300 * DT_US, DT_US))
    assert {(m.fields_updated, m.id) for m in sensors} == {(7167, 0)}
    acc = np.array([(m.xacc, m.yacc, m.zacc) for m in sensors])
    assert acc.mean(axis=0) == pytest.approx([0.0, 0.0, -9.81], abs=0.03)  # 0.05 m/s^2 noise / sqrt(300)
    assert 0.03 < acc[:, 2].std() < 0.08
    gyro = np.array([(m.xgyro, m.ygyro, m.zgyro) for m in sensors])
    assert np.abs(gyro.mean(axis=0)).max() < 0.005 and gyro.std() > 0.005
    mag = np.array([(m.xmag, m.ymag, m.zmag) for m in sensors])
    assert np.linalg.norm(mag.mean(axis=0)) == pytest.approx(math.dist((0, 0, 0), (0.21506, 0.01021, 0.42974)), abs=0.005)
    assert sensors[0].abs_pressure == pytest.approx(955.97, abs=0.1)
    assert sensors[0].temperature == pytest.approx(15 - 0.0065 * 488, abs=0.01)
    assert not [m for m in msgs if m.get_type() == "HIL_STATE_QUATERNION"]  # until PX4 asks


def test_gps_at_10_hz_in_px4_units(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        msgs = px4.collect(251)  # frames 1..251: GPS at frames 25, 50, ..., 250
        px4.close()
    gps = [m for m in msgs if m.get_type() == "HIL_GPS"]
    assert len(gps) == 10
    now_us = time.time() * 1e6
    for g in gps:
        assert abs(g.lat - HOME_LAT_E7) < 100 and abs(g.lon - HOME_LON_E7) < 150  # 0.1 m std; 1e-7 deg ~ 1 cm
        assert abs(g.alt - HOME_ALT_MM) < 1000
        assert (g.fix_type, g.eph, g.epv) == (3, 30, 40) and g.satellites_visible >= 6
        assert max(abs(g.vn), abs(g.ve), abs(g.vd)) < 30  # cm/s, 5 cm/s noise
        assert abs(g.time_usec - now_us) < 60e6  # UTC epoch microseconds
    assert [g.time_usec - gps[0].time_usec for g in gps] == [i * 100_000 for i in range(10)]


def test_state_quaternion_at_the_interval_px4_requests(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        px4.send(mavlink2.MAVLink_command_long_message(0, 0, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                       mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20000,
                                                       0, 0, 0, 0, 0))
        msgs = px4.collect(400)
        px4.close()
    acks = [m for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert acks and acks[0].result == mavlink2.MAV_RESULT_ACCEPTED
    first = next(i for i, m in enumerate(msgs) if m.get_type() == "HIL_STATE_QUATERNION")
    tail = msgs[first:]
    states = [m for m in tail if m.get_type() == "HIL_STATE_QUATERNION"]
    assert len(_sensors(tail)) / len(states) == pytest.approx(5, abs=0.2)
    s = states[-1]
    assert s.zacc == pytest.approx(-9810, abs=5)  # mm/s^2, as PX4 reads it
    assert (s.lat, s.lon) == (HOME_LAT_E7, HOME_LON_E7) and abs(s.alt - HOME_ALT_MM) <= 1
    assert s.attitude_quaternion == pytest.approx([math.sqrt(0.5), 0, 0, math.sqrt(0.5)], abs=1e-3)  # facing east


def test_one_step_per_controls_with_matching_time(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4", "--px4-wait-ms", "900") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        last = px4.lock()
        assert last is not None
        t = last.time_usec
        for i in range(60):
            px4.controls(t, (1.0,) * 4)  # full throttle: the vehicle lifts off
            s = px4.next_sensor()
            assert s.time_usec == t + DT_US
            t = s.time_usec
            if i % 20 == 0:
                assert px4.drain(0.2) is None  # nothing more until the next controls
        assert s.zacc < -20.0  # rotors at Wmax: about 4 b Wmax^2 / m = 43 m/s^2 up
        px4.controls(t - DT_US)  # stale: no step
        px4.controls(t + 123)  # wrong time: no step
        assert px4.drain(0.3) is None
        px4.controls(t)
        assert px4.next_sensor().time_usec == t + DT_US
        px4.close()


def test_bounded_wait_steps_on_and_is_logged(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4", "--px4-wait-ms", "50") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        px4.controls(px4.next_sensor().time_usec)  # locks the step; then PX4 falls silent
        sensors = [px4.next_sensor(1.0) for _ in range(30)]
        assert None not in sensors
        times = [s.time_usec for s in sensors]
        assert times == list(range(times[0], times[0] + 30 * DT_US, DT_US))
        deadline = time.monotonic() + 20.0   # on a loaded machine the 30 may have been sent before the lock
        while "no HIL_ACTUATOR_CONTROLS for t=" not in sitl.log():
            assert time.monotonic() < deadline, "no expired wait logged"
            assert px4.next_sensor(1.0) is not None   # every wait bounded: the vehicle steps on
        px4.close()
        log = sitl.log()
    assert "no HIL_ACTUATOR_CONTROLS for t=" in log and "within 50 ms" in log


def _reconnect(px4: FakePx4, sitl: Px4Sitl) -> FakePx4:
    px4.close()
    return FakePx4(sitl.tcp_port)


def test_reset_on_reconnect_and_on_heartbeat_after_silence(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4", "--px4-wait-ms", "900") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        t = px4.lock().time_usec
        for _ in range(100):
            px4.controls(t, (1.0,) * 4)
            t = px4.next_sensor().time_usec
        assert t > 100 * DT_US
        px4 = _reconnect(px4, sitl)
        s = px4.next_sensor()
        assert s.time_usec == DT_US and s.zacc == pytest.approx(-9.81, abs=0.3)  # back on the ground at t = dt
        t = px4.lock().time_usec
        for _ in range(50):
            px4.controls(t, (1.0,) * 4)
            t = px4.next_sensor().time_usec
        time.sleep(1.2)  # PX4 silent: the waits expire, the vehicle runs on
        px4.heartbeat()
        restarted = any(px4.next_sensor().time_usec == DT_US for _ in range(2000))
        assert restarted
        px4.close()
        log = sitl.log()
    assert "reset (PX4 connected)" in log and "HEARTBEAT after" in log


def test_bad_input_does_not_stop_the_link(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4", "--px4-wait-ms", "900") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        t = px4.lock().time_usec
        px4.sock.sendall(bytes(x for x in range(256) if x not in (0xFD, 0xFE)) * 4)  # no frame start
        px4.controls(t, (math.nan, 0.0, 0.0, 0.0))  # rejected, no step
        px4.send(mavlink2.MAVLink_command_long_message(0, 0, 12345, 0, 0, 0, 0, 0, 0, 0, 0))
        assert px4.recv().get_type() == "COMMAND_ACK"
        assert px4.drain(0.3) is None
        px4.controls(t, (0.5,) * 4)
        assert px4.next_sensor().time_usec == t + DT_US
        px4.close()
        assert sitl.proc.poll() is None


def test_ground_stations_see_the_truth_and_cannot_drive(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        px4.collect(20)
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.settimeout(2.0)
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        parser = mavlink2.MAVLink(None)
        addr = ("127.0.0.1", sitl.udp_port)
        gcs.sendto(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav), addr)
        gcs.sendto(mavlink2.MAVLink_hil_actuator_controls_message(0, [1.0] * 16, 0, 0).pack(mav), addr)
        gcs.sendto(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0)
                   .pack(mav), addr)
        types, texts = set(), []
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not ({"ATTITUDE", "LOCAL_POSITION_NED"} <= types and len(texts) > 1):
            px4.drain(0.0)
            try:
                data = gcs.recv(65535)
            except socket.timeout:
                break
            for m in parser.parse_buffer(data) or []:
                types.add(m.get_type())
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
        gcs.close()
        assert px4.next_sensor().time_usec > 20 * DT_US  # no reset under PX4
        px4.close()
    assert {"ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT"} <= types
    assert any("PX4 drives" in t for t in texts) and any("restart PX4 to reset" in t for t in texts)


@pytest.mark.parametrize("bad", [["--px4-wait-ms", "0"], ["--px4-port", "70000"], ["--sensor-seed", "-1"]])
def test_bad_px4_options_exit_2_with_one_line(bad):
    out = subprocess.run([sys.executable, "-m", "sitl", "--px4", "--no-zenoh", "--listen", "udp:127.0.0.1:0", *bad],
                         cwd=ROOT, capture_output=True, text=True, timeout=20)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "error" in out.stderr
