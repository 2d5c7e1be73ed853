"""Being a vehicle for ground stations: heartbeats, the observer stream, commands, one driver at a
time, free-run, the tlog, and a real MAVProxy downloading all parameters and seeing ATTITUDE."""
from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from collections import Counter

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from wire import params as wire_params
from support.processes import stop_process
from support.sitl import Client, running_sitl

DT_US = 10_000


@pytest.fixture(scope="module")
def sitl():
    with running_sitl("--param", "INIT_Z=5") as s:
        yield s


@pytest.fixture
def pair(sitl):
    driver, observer = Client(sitl.addr, sysid=250), Client(sitl.addr, sysid=251)
    driver.reset()
    observer.heartbeat()
    yield driver, observer
    driver.close()
    observer.close()


def test_observer_gets_heartbeat_and_stream(pair):
    _, observer = pair
    seen = Counter()
    hb = None
    for m in observer.messages(2.5):
        seen[m.get_type()] += 1
        if m.get_type() == "HEARTBEAT":
            hb = m
    for t in ("HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "SYS_STATUS"):
        assert seen[t] >= 1, seen
    assert hb.type == mavlink2.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink2.MAV_AUTOPILOT_GENERIC


def test_driver_gets_bundles_observer_gets_stream(pair):
    driver, observer = pair
    start = observer.wait("GLOBAL_POSITION_INT")
    assert start.relative_alt == 5000 and start.alt == 493000   # INIT_Z = 5 m above home
    driver_types = Counter()
    for k in range(100):   # free fall for 1 s of sim time
        driver.controls(k * DT_US, [0.0] * 4)
        while True:
            msgs = driver.datagram(5.0)
            driver_types.update(m.get_type() for m in msgs)
            if msgs[-1].get_type() == "HIL_STATE_QUATERNION" and msgs[-1].time_usec == (k + 1) * DT_US:
                break
        if k == 0:
            driver_types.clear()   # before its first step the driver was an observer like any peer
    assert "ATTITUDE" not in driver_types and "GLOBAL_POSITION_INT" not in driver_types
    later = observer.wait("GLOBAL_POSITION_INT", pred=lambda m: m.time_boot_ms == 1000)
    # 1 s of free fall from rest: 0.5 g t^2 = 4.905 m lower, falling at g t = 9.81 m/s
    assert later.relative_alt == pytest.approx(5000 - 4905, abs=2)
    assert later.vz == pytest.approx(981, abs=1)


def test_second_driver_rejected_until_release(pair):
    driver, observer = pair
    driver.step(0, [0.1] * 4)
    observer.controls(DT_US, [0.1] * 4)
    msgs = observer.wait_datagram("STATUSTEXT")
    name = f"127.0.0.1:{driver.sock.getsockname()[1]} sysid 250"
    assert any(m.get_type() == "STATUSTEXT" and m.text == f"rejected: {name} drives" for m in msgs)
    assert msgs[-1].get_type() == "HIL_STATE_QUATERNION" and msgs[-1].time_usec == DT_US
    driver.command(mavlink2.MAV_CMD_USER_4)   # MAV_CMD_RELEASE: the driver gives the vehicle up
    assert driver.wait("COMMAND_ACK", pred=lambda m: m.command == mavlink2.MAV_CMD_USER_4).result == 0
    observer.reset()    # then any peer may reset and drive
    assert observer.step(0, [0.1] * 4)[3].time_usec == DT_US


def test_set_message_interval_and_request_message(pair):
    _, observer = pair
    observer.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_ATTITUDE, -1)
    ack = observer.wait("COMMAND_ACK", pred=lambda m: m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    list(observer.messages(0.3))
    assert not any(m.get_type() == "ATTITUDE" for m in observer.messages(1.2))
    observer.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 100_000)
    observer.wait("COMMAND_ACK")
    observer.wait("HIL_STATE_QUATERNION", timeout_s=2.0)
    observer.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_PARAM_VALUE, 100_000)
    assert observer.wait("COMMAND_ACK").result == mavlink2.MAV_RESULT_DENIED
    observer.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    msgs = observer.wait_datagram("COMMAND_ACK", pred=lambda m: m.command == mavlink2.MAV_CMD_REQUEST_MESSAGE)
    types = [m.get_type() for m in msgs]
    assert types[types.index("COMMAND_ACK") + 1] == "AUTOPILOT_VERSION"


def test_every_command_acknowledged(pair):
    _, observer = pair
    for cmd in (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, mavlink2.MAV_CMD_NAV_TAKEOFF, 12345):
        observer.command(cmd, 1)
        ack = observer.wait("COMMAND_ACK", pred=lambda m: m.command == cmd)
        assert ack.result == mavlink2.MAV_RESULT_UNSUPPORTED


def _take_over(c: Client, timeout_s: float = 10.0) -> int:
    """Step a free-running vehicle at its current frame until the SITL takes the step (at --realtime
    5 the free run moves on every 2 ms of wall time: controls for a frame it has left are rejected,
    and the next try is at the newer frame); the time of the bundle our step brought."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        c.heartbeat()
        t_us = c.bundle()[3].time_usec
        c.controls(t_us, [0.0] * 4)
        try:
            ours = c.bundle(timeout_s=1.0, time_usec=t_us + DT_US)
        except TimeoutError:
            continue   # rejected, the free run went on past t_us + DT_US meanwhile
        if not any(m.get_type() == "STATUSTEXT" and m.text.lower().startswith("rejected") for m in c.pending):
            return ours[3].time_usec
    raise AssertionError(f"no step of ours taken within {timeout_s} s")


def test_free_run_advances_by_itself_and_a_driver_takes_over(tmp_path):
    with running_sitl("--realtime", "5", "--param", "INIT_Z=1") as s:
        c = Client(s.addr)
        try:
            c.heartbeat()
            first = c.bundle()[3].time_usec
            t = [m.time_boot_ms for m in c.messages(1.5) if m.get_type() == "ATTITUDE"]
            assert len(t) >= 3 and t == sorted(t) and t[-1] > t[0] + 100 and t[0] >= first // 1000
            c.reset()   # in a free run the reset does not take the vehicle: it runs on from t = 0
            ours = _take_over(c)   # stepped by us...
            time.sleep(0.3)
            c.heartbeat()
            assert c.bundle()[3].time_usec == ours    # ...and no longer by itself
        finally:
            c.close()


def test_tlog_records_in_and_out(tmp_path):
    path = tmp_path / "run.tlog"
    with running_sitl("--tlog", str(path)) as s:
        c = Client(s.addr)
        try:
            c.reset()
            for k in range(10):
                c.step(k * DT_US, [0.2] * 4)
        finally:
            c.close()
    log = mavutil.mavlink_connection(str(path))
    seen = Counter()
    while (m := log.recv_msg()) is not None:
        seen[m.get_type()] += 1
    assert seen["HIL_ACTUATOR_CONTROLS"] == 10 and seen["COMMAND_LONG"] == 2   # the reset, the release at close
    assert seen["HIL_STATE_QUATERNION"] == 11 and seen["COMMAND_ACK"] == 2


def run_mavproxy(port: int, tmp_path, *args: str, timeout_s: float = 45.0) -> tuple[int | None, list[str]]:
    """A real MAVProxy, non-interactive, until it has received the parameters and 1.5 s more:
    (the count it announced or None, every line it printed)."""
    cmd = [os.path.join(os.path.dirname(sys.executable), "mavproxy.py"), f"--master=udpout:127.0.0.1:{port}",
           "--non-interactive", f"--state-basedir={tmp_path}", f"--logfile={tmp_path / 'mavproxy.tlog'}", *args]
    # stdout unbuffered: a buffered readline after select would take lines that came together and
    # leave the "Received" one unseen until MAVProxy prints again (a reader late on a busy machine)
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, bufsize=0)
    received = None
    out = []
    try:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            ready, _, _ = select.select([proc.stdout], [], [], 0.2)
            if ready:
                line = proc.stdout.readline().decode(errors="replace")
                if not line:
                    break
                out.append(line)
                if line.startswith("Received ") and "parameters" in line:
                    received = int(line.split()[1])
                    end = min(end, time.monotonic() + 1.5)   # let the stream run into its log
    finally:
        stop_process(proc, 10.0)
        proc.stdout.close()
    return received, out


def test_mavproxy_downloads_parameters_and_sees_attitude(sitl, tmp_path):
    received, out = run_mavproxy(sitl.port, tmp_path, "--default-modules=param", "--cmd=param fetch")
    assert received == len(wire_params.TABLE), "".join(out)
    log = mavutil.mavlink_connection(str(tmp_path / "mavproxy.tlog"))
    seen = Counter()
    while (m := log.recv_msg()) is not None:
        seen[m.get_type()] += 1
    # every PARAM_VALUE came (MAVProxy's own count above); its log writer, a thread behind a queue,
    # may not have written them all when it is stopped on a busy machine
    assert seen["ATTITUDE"] >= 1 and seen["PARAM_VALUE"] >= 1, seen
    saved = (tmp_path / "mav.parm").read_text() if (tmp_path / "mav.parm").exists() else ""
    assert not saved or "SIM_MASS" in saved


def test_mavproxy_first_screen_is_clean(sitl, tmp_path):
    """All of MAVProxy's default modules: no fence breach (SYS_STATUS health), no FTP time-out (the
    SITL NAKs the FTP parameter download, so MAVProxy falls back to PARAM_REQUEST_LIST at once)."""
    received, out = run_mavproxy(sitl.port, tmp_path)
    text = "".join(out)
    assert received == len(wire_params.TABLE), text
    # In MAVProxy's log: the SITL NAKed each FTP open of MAVProxy's (one, or more where a late NAK
    # crossed a resend), and MAVProxy asked for the parameter list after the NAK, not after the
    # download's time-out (a SITL that ignored the open would leave it unanswered and fail this).
    log = mavutil.mavlink_connection(str(tmp_path / "mavproxy.tlog"))
    sequence = []
    while (m := log.recv_msg()) is not None:
        if m.get_type() == "FILE_TRANSFER_PROTOCOL":   # payload: seq (2), session, opcode, size, req_opcode
            opcode, request = m.payload[3], m.payload[5]
            sequence.append(("open" if opcode == mavlink2.MAV_FTP_OPCODE_OPENFILERO else "nak of open"
                             if (opcode, request) == (mavlink2.MAV_FTP_OPCODE_NAK, mavlink2.MAV_FTP_OPCODE_OPENFILERO)
                             else "ftp", m.get_srcSystem()))
        elif m.get_type() == "PARAM_REQUEST_LIST":
            sequence.append(("list", m.get_srcSystem()))
    kinds = [w for w, _ in sequence]
    assert kinds.count("open") >= 1 and kinds.count("nak of open") == kinds.count("open"), sequence
    assert sequence.index(("nak of open", 1)) < sequence.index(("list", 255)), sequence
    for bad in ("fence", "FTP", "timed out", "ftp open failed"):
        assert bad not in text, text


def test_the_ground_station_port_gets_heartbeats_and_the_stream_unasked():
    """QGroundControl's habit: it listens on UDP 14550 and finds the vehicle that sends there
    (here a port of the test's own, given as --gcs-stream)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", 0))
        gcs.settimeout(10)
        proc = subprocess.Popen([sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", "--no-zenoh",
                                 "--gcs-stream", f"udp:127.0.0.1:{gcs.getsockname()[1]}"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            mav = mavlink2.MAVLink(None)
            seen: set[str] = set()
            while not {"HEARTBEAT", "ATTITUDE"} <= seen:   # never a byte sent to the SITL
                seen |= {m.get_type() for m in mav.parse_buffer(gcs.recv(65535)) or []}
        finally:
            stop_process(proc)
