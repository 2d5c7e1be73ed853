"""The SITL's faults: the timeline grammar (wire/faults.py), the fault state of a vehicle core
(sitl/faults.py: events at the frames of each start and end, MAV_CMD_INJECT_FAILURE's
acknowledgements, FAILURE_TYPE_OK, resets), `--fault` on the command line (bad ones: exit 2), and
a live SITL whose ground station sees the fault's STATUSTEXTs, also in the tlog."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from sitl.core import VehicleCore
from sitl.gcs_stream import GcsStream
from sitl.geo import Home
from sitl.sensors import SensorParams, SensorSuite
from support.profiles import Px4Sitl, running
from support.px4 import FakePx4
from support.sitl import Client, running_sitl
from vehicle import Params, hover_rotor_speed_radps
from vehicle.faults import frame_of
from wire.faults import FaultSpec, FaultSpecError, load_toml, parse

W_H = hover_rotor_speed_radps(Params().airframe)
C_H = 0.005 * W_H ** 2 / 900.0 / 16.8


def test_the_grammar():
    assert parse("10s motor 2 thrust 0.7 for 5s", 4) == FaultSpec("motor", "thrust", 10.0, 15.0, 2, (0.7,),
                                                                   "10s motor 2 thrust 0.7 for 5s")
    assert parse("500ms gps lost until 2").start_s == 0.5 and parse("500ms gps lost until 2").end_s == 2.0
    assert parse("1 payload -0.2 inertia 1e-4 1e-4 2e-4").values == (-0.2, 1e-4, 1e-4, 2e-4, 0.0, 0.0, 0.0)
    assert parse("1 payload 0.1 at 0.05 0 0.02 inertia 1e-4 1e-4 2e-4").values == (0.1, 1e-4, 1e-4, 2e-4, 0.05, 0.0, 0.02)
    assert parse("0s motor 3 stuck").values == () and parse("0s motor 3 stuck 400").values == (400.0,)
    assert parse("2s battery cell 1").kind == "cell" and parse("2s baro drift 0.5").values == (0.5,)


@pytest.mark.parametrize("text, message", [
    ("10s rotor 2 off", "unknown target 'rotor'"),
    ("10s motor 5 off", "motor 5 is not one of the motors 1..4"),
    ("-1s motor 2 off", "start '-1s' is negative"),
    ("10s motor 2 off for -1s", "for '-1s' is negative"),
    ("10s motor 2 off until 5s", "its end .5 s. is not after its start .10 s."),
    ("10s motor 2 thrust", "motor thrust takes 1 value, got 0"),
    ("10s gps noise 2", "gps: unknown fault 'noise'"),
    ("soon motor 1 off", "start 'soon' is not a time"),
])
def test_bad_lines_name_what_is_wrong(text, message):
    with pytest.raises(FaultSpecError, match=message):
        parse(text, 4)


def test_a_payload_offset_is_given_body_frd_and_reaches_the_vehicle_flu():
    from sitl.faults import convert
    (f,), _ = convert([parse("1s payload 0.1 inertia 1e-4 2e-4 3e-4 at 0.1 0.02 0.03 for 2s")])
    assert (f.value, f.inertia_kgm2, f.at_m_flu, f.end_s) == (0.1, (1e-4, 2e-4, 3e-4), (0.1, -0.02, -0.03), 3.0)
    assert "at 0.1 -0.02 -0.03 FLU" in f.describe()
    for bad in ("1s payload 0.1 at 1 2", "1s payload 0.1 at 1 2 3 at 1 2 3", "1s payload 0.1 size 1 2 3", "1s payload"):
        with pytest.raises(FaultSpecError, match="payload"):
            parse(bad)


def test_a_toml_fault_file(tmp_path):
    path = tmp_path / "f.toml"
    path.write_text('faults = ["1s motor 1 off for 2s", "3s gps lost"]\n')
    assert [s.target for s in load_toml(path, 4)] == ["motor", "gps"]
    path.write_text('faults = ["1s motor 9 off"]\n')
    with pytest.raises(FaultSpecError, match="f.toml: fault '1s motor 9 off'"):
        load_toml(path, 4)


class Recorder:
    """A telemetry hook that keeps the events."""

    def __init__(self):
        self.events = []

    def frame(self, sim):
        pass

    def event(self, kind, text):
        self.events.append((kind, text))

    def params(self, values):
        pass


def _core(*lines, **initial):
    p = Params().replace("ground", enabled=False).replace("initial", pos_enu_m=(0.0, 0.0, 50.0),
                                                           rotor_radps=(W_H,) * 4)
    core = VehicleCore(p, Home(), 1, Recorder())
    core.faults.configure([parse(x, 4) for x in lines])
    return core


def _hover(core, frames):
    for _ in range(frames):
        core.step((0.005 * W_H ** 2 / 900.0,) * 4)


def test_each_start_and_end_is_an_event_and_a_statustext_for_the_ground_stations_at_its_frame():
    core = _core("0.05s motor 2 off for 0.1s", "0s baro drift 0.5")
    stream = GcsStream(0.0)
    assert core.faults.notices(stream) == []         # a peer gets what comes after it is known
    events = core.telemetry.events
    assert ("fault", "fault start: baro drift 0.5") in events
    seen = {text: 0 for _, text in events}
    for _ in range(20):
        _hover(core, 1)
        if events[-1][1] not in seen:
            seen[events[-1][1]] = core.sim.k
        if core.sim.k < 5:
            assert core.sim.rates_radps_flu == (0.0, 0.0, 0.0)
    # at the first frames whose start times are >= 0.05 s and >= 0.05 s + 0.1 s (t_16: 0.05 + 0.1 > 0.15)
    assert seen == {"fault start: baro drift 0.5": 0, "fault start: motor 2 off": frame_of(0.05, 0.01),
                    "fault end: motor 2 off": frame_of(0.05 + 0.1, 0.01)} and frame_of(0.05, 0.01) == 5
    assert [m.text for m in core.faults.notices(stream)] == ["fault start: motor 2 off", "fault end: motor 2 off"]
    assert core.sim.rates_radps_flu[0] > 0.0       # the right rotor's lost thrust rolled it right


def _inject(core, unit, kind, instance, stream=None):
    return core.handle(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_INJECT_FAILURE, 0,
                                                             unit, kind, instance, 0, 0, 0, 0), stream or GcsStream(0.0))


def test_inject_failure_accepted_only_when_applied_and_cleared_by_ok():
    core = _core()
    _hover(core, 2)
    stream = GcsStream(0.0)   # the sender's, first seen with its command: it gets the notice too
    (ack,) = _inject(core, mavlink2.FAILURE_UNIT_SYSTEM_MOTOR, mavlink2.FAILURE_TYPE_OFF, 3, stream)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert [m.text for m in core.faults.notices(stream)] == ["fault start: motor 3 off"]
    _hover(core, 3)
    assert core.sim.rates_radps_flu[1] < 0.0       # the rear rotor off: nose up
    for _ in range(3):   # repeated, it replaces itself
        _inject(core, mavlink2.FAILURE_UNIT_SYSTEM_MOTOR, mavlink2.FAILURE_TYPE_OFF, 3)
    assert len(core.sim.faults.faults) == 1
    (ack,) = _inject(core, mavlink2.FAILURE_UNIT_SYSTEM_MOTOR, mavlink2.FAILURE_TYPE_OK, 3)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED and not core.sim.faults
    for unit, kind, instance, text in [
            (mavlink2.FAILURE_UNIT_SYSTEM_BATTERY, mavlink2.FAILURE_TYPE_OFF, 0, "battery off not supported"),
            (mavlink2.FAILURE_UNIT_SYSTEM_MOTOR, mavlink2.FAILURE_TYPE_GARBAGE, 1, "motor garbage not supported"),
            (mavlink2.FAILURE_UNIT_SYSTEM_MOTOR, mavlink2.FAILURE_TYPE_OFF, 5, "no motor 5"),
            (mavlink2.FAILURE_UNIT_SENSOR_GPS, mavlink2.FAILURE_TYPE_OFF, 0, "this profile sends no sensors"),
            (mavlink2.FAILURE_UNIT_SYSTEM_RC_SIGNAL, mavlink2.FAILURE_TYPE_OK, 0, "rc signal faults not supported")]:
        ack, status = _inject(core, unit, kind, instance)
        assert ack.result == mavlink2.MAV_RESULT_UNSUPPORTED and text in status.text, status.text
    assert not core.sim.faults and not core.faults.sensors


def test_injected_sensor_faults_act_on_the_sensor_suite_and_a_reset_clears_them():
    core = _core()
    suite = SensorSuite(SensorParams(), core.home, core.faults.sensors)
    (ack,) = _inject(core, mavlink2.FAILURE_UNIT_SENSOR_GYRO, mavlink2.FAILURE_TYPE_OFF, 0)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert suite.read_imu(core.sim).gyro_radps_frd is None
    (ack,) = _inject(core, mavlink2.FAILURE_UNIT_SYSTEM_MOTOR, mavlink2.FAILURE_TYPE_STUCK, 0)
    _hover(core, 3)
    assert core.sim.rotor_radps == pytest.approx((W_H,) * 4)
    core.reset()
    assert not core.sim.faults and not core.faults.sensors
    assert suite.read_imu(core.sim).gyro_radps_frd is not None


def _sitl_cli(*args):
    return subprocess.run([sys.executable, "-m", "sitl", "--no-zenoh", "--listen", "udp:127.0.0.1:0", *args],
                          capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize("line, message", [
    ("1s lidar off", "unknown target 'lidar'"), ("1s motor 5 off", "motor 5 is not one"),
    ("-2s motor 1 off", "negative"), ("5s motor 1 off until 1s", "not after its start"),
    ("1s gps lost", "this profile sends no sensors"),
])
def test_a_bad_fault_option_is_one_line_and_exit_2_and_nothing_runs(line, message, tmp_path):
    tlog = tmp_path / "run.tlog"
    tlog.write_bytes(b"an earlier flight")
    r = _sitl_cli("--fault", line, "--tlog", str(tlog))
    assert r.returncode == 2 and r.stdout == "" and message in r.stderr and len(r.stderr.splitlines()) == 1
    if "sends no sensors" not in message:   # a line wrong in itself is found before the --tlog is opened
        assert tlog.read_bytes() == b"an earlier flight"


@pytest.mark.parametrize("line, names", [("1s gyro bias 0.1 0 0", "SIM_GYR1_BIAS_X/Y/Z"), ("2s gps lost for 10s", "SIM_GPS1_ENABLE"),
                                         ("0s baro drift 0.5", "SIM_BARO_DRIFT")])
def test_the_ardupilot_profile_refuses_sensor_faults_naming_its_own_parameters(line, names):
    """ArduPilot simulates its sensors from the state we send: ours would not reach them (or, on
    the position, would move its barometer too), so a sensor fault is one line naming its SIM_."""
    r = _sitl_cli("--ardupilot", "--ardupilot-port", "0", "--fault", line)
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.splitlines()) == 1, r.stderr
    assert names in r.stderr and "simulates its own sensors" in r.stderr


def test_a_live_sitl_runs_the_timeline_and_its_ground_station_sees_it_also_in_the_tlog(tmp_path):
    tlog = tmp_path / "run.tlog"
    init = [a for i in range(1, 5) for a in ("--param", f"INIT_W{i}={W_H!r}")]
    with running_sitl("--param", "INIT_Z=20", *init, "--fault", "0.05s motor 2 off for 0.1s", "--tlog", str(tlog)) as s:
        driver, gcs = Client(s.addr), Client(s.addr, sysid=254)
        gcs.heartbeat()
        gcs.wait("HEARTBEAT")
        rolls = [driver.step(k * 10_000, [C_H] * 4)[1].rollspeed for k in range(20)]
        assert rolls[:5] == [0.0] * 5 and rolls[6] > 0.0
        texts = []
        for m in gcs.messages(5.0):
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
                if len(texts) == 2:
                    break
        assert texts == ["fault start: motor 2 off", "fault end: motor 2 off"]
        driver.close()
        gcs.close()
    log = mavutil.mavlink_connection(str(tlog))
    logged = []
    while (m := log.recv_match(type="STATUSTEXT")) is not None:
        logged.append(m.text)
    assert "fault start: motor 2 off" in logged and "fault end: motor 2 off" in logged


def test_a_fake_px4_sees_the_sensor_faults_of_the_timeline_and_of_inject_failure(tmp_path):
    """The PX4 profile (free-running at 4x): the magnetometer off in [0.2, 0.4) s leaves its bits
    out of HIL_SENSOR's fields_updated, the GPS lost sends fix type 1; INJECT_FAILURE of the gyro
    from a ground station is ACCEPTED there (this profile sends sensors) and silences it."""
    mag_bits, gyro_bits = 0b111 << 6, 0b111 << 3
    with running(Px4Sitl, tmp_path, "--realtime", "4", "--fault", "0.2s mag off for 0.2s", "--fault", "0s gps lost") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        msgs = px4.collect(150)
        sensors = [m for m in msgs if m.get_type() == "HIL_SENSOR"]
        assert all(m.fields_updated == (7167 & ~mag_bits if 200_000 <= m.time_usec < 400_000 else 7167)
                   for m in sensors)
        assert {m.fix_type for m in msgs if m.get_type() == "HIL_GPS"} == {1}
        gcs = Client(("127.0.0.1", sitl.udp_port), sysid=254)
        gcs.command(mavlink2.MAV_CMD_INJECT_FAILURE, mavlink2.FAILURE_UNIT_SENSOR_GYRO, mavlink2.FAILURE_TYPE_OFF, 0)
        assert gcs.wait("COMMAND_ACK").result == mavlink2.MAV_RESULT_ACCEPTED
        later = [m.fields_updated & gyro_bits for m in px4.collect(400) if m.get_type() == "HIL_SENSOR"]
        silenced = later.index(0) if 0 in later else len(later)   # what was in flight before it comes first
        assert len(later) - silenced >= 10 and not any(later[silenced:]), "the gyro silenced, and it stays so"
        gcs.close()
        px4.close()


def test_gcs_scripts_commands_check_their_fault_lines_and_refuse_them_with_connect():
    for args, message in [(["line", "--fault", "1s motor 7 off"], "motor 7 is not one of the motors 1..4"),
                          (["takeoff", "--fault", "1s motor 1 off", "--connect", "udp:127.0.0.1:9"],
                           "--fault needs the SITL started here")]:
        r = subprocess.run([sys.executable, "-m", "gcs_scripts", *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr


def test_a_param_set_the_timeline_would_not_survive_is_refused_and_changes_nothing():
    core = _core("5s payload -0.3")
    msg = mavlink2.MAVLink_param_set_message(1, 1, b"SIM_MASS", 0.25, mavlink2.MAV_PARAM_TYPE_REAL32)
    accepted, replies = core.set_param(msg)
    assert not accepted and "fault timeline would not apply" in replies[1].text
    assert core.sim.params.airframe.mass_kg == core.requested.airframe.mass_kg == 0.468
