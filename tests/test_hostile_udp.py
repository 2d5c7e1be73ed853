"""Hostile input on the SITL's MAVLink UDP link (issue 24: #1, #2, #3, #4, #6, #9): payload fields
named `id`, non-finite message intervals, a state that leaves the finite range, a full disk under
--tlog, amplification, floods of observers and foreign traffic in the tlog, a signed frame with a
clock a day ahead. Each case ends with the SITL still answering; the process exits cleanly."""
from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl import server, tlog
from wire import params as wire_params
from support.sitl import SIGNING_EPOCH_S, Client, SitlProcess, running_sitl

DT_US = 10_000
C = [0.2] * 4


@pytest.fixture(scope="module")
def sitl():
    with running_sitl() as s:
        yield s


def _alive(c: Client, t_us: int) -> None:
    """The SITL answers a step from t_us with the bundle of t_us + dt."""
    assert c.step(t_us, C)[3].time_usec == t_us + DT_US


def test_payload_field_named_id_is_not_the_message_id(sitl):
    c = Client(sitl.addr)
    try:
        c.reset()
        for text_id in (mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, 0, 76):   # 21: the list, 0: a bundle
            c.send(mavlink2.MAVLink_statustext_message(6, b"hello", text_id, 0))
        c.send(mavlink2.MAVLink_battery_status_message(93, 0, 0, 0, [0] * 10, 0, 0, 0, 0))
        c.send(mavlink2.MAVLink_raw_imu_message(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 11, 0))
        answered = {m.get_type() for m in c.messages(0.5)}       # the default stream only: none asks anything
        assert not answered & {"PARAM_VALUE", "HIL_STATE_QUATERNION", "ACTUATOR_OUTPUT_STATUS"}, answered
        _alive(c, 0)
        assert "internal_error" not in c.drops()
    finally:
        c.close()


@pytest.mark.parametrize("param1, param2", [(math.inf, 1e5), (30, math.inf), (30, math.nan), (30, -math.inf),
                                            (30, 1e30), (math.nan, 1e5), (1e30, 1e5), (-5, 1e5)])
def test_non_finite_or_huge_message_interval_denied(sitl, param1, param2):
    c = Client(sitl.addr)
    try:
        c.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, param1, param2)
        ack = c.wait("COMMAND_ACK", timeout_s=2.0)
        assert ack.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL and ack.result == mavlink2.MAV_RESULT_DENIED
        assert "internal_error" not in c.drops()
    finally:
        c.close()


def test_state_leaving_the_finite_range_holds_the_vehicle_and_says_so():
    with running_sitl("--param", "INIT_VY=1000", "--param", "DRAG_CDA_Y=10") as s:
        driver, observer = Client(s.addr), Client(s.addr)
        try:
            observer.heartbeat()
            observer.bundle()
            driver.reset()
            bundles = [driver.step(k * DT_US, C) for k in range(20)]
            assert [b[3].time_usec for b in bundles] == [(k + 1) * DT_US for k in range(20)]   # time goes on
            held = bundles[-1][0]
            assert all(math.isfinite(v) for v in (held.x, held.y, held.z, held.vx, held.vy, held.vz))
            assert (held.x, held.y) == (bundles[-2][0].x, bundles[-2][0].y)                     # held
            texts = [m.text for m in observer.messages(1.0) if m.get_type() == "STATUSTEXT"]
            assert any(t.startswith("held: state not finite") for t in texts), texts
            assert driver.drops().get("state_not_finite") == 1
            assert driver.reset()[3].time_usec == 0                                             # a reset ends it
        finally:
            driver.close()
            observer.close()


def test_full_disk_under_tlog_logs_once_and_flies_on():
    s = SitlProcess("--tlog", "/dev/full")
    c = Client(s.addr)
    try:
        c.reset()
        for k in range(300):                       # far more than one buffer of the tlog file
            _alive(c, k * DT_US)
    finally:
        c.close()
        rc, err = s.stop()
    assert rc == 0 and "Traceback" not in err, err
    assert err.count("logging stopped") == 1, err


def _answer_bytes(msgs) -> int:
    """Bytes of the PARAM_VALUEs among msgs (the stream and heartbeats are no answers)."""
    return sum(len(m.get_msgbuf()) for m in msgs if m.get_type() == "PARAM_VALUE")


def test_answers_bounded_per_datagram_and_per_peer(sitl):
    c = Client(sitl.addr)
    try:
        request = mavlink2.MAVLink_param_request_list_message(1, 1).pack(c.enc)
        c.send_raw(request * (server.MAX_DATAGRAM_IN // len(request)))   # as many requests as a datagram takes
        got = _answer_bytes(c.messages(0.5))
        assert 0 < got <= server.ANSWER_BYTES_PER_DATAGRAM
        c.send_raw(request * (65000 // len(request)))                    # longer than a datagram may be
        for _ in range(40):                                              # one request per datagram, 40 at once
            c.send_raw(request)
        got = _answer_bytes(c.messages(0.5))
        assert got <= server.PEER_ANSWER_BYTES_PER_S * 1.6   # the bucket, plus its refill over the burst
        drops = c.drops()
        assert drops["oversize_datagram"] >= 1 and drops["answer_budget"] > 0, drops
    finally:
        c.close()
    other = Client(sitl.addr)                                            # others are served as before
    try:
        other.send(mavlink2.MAVLink_param_request_list_message(1, 1))
        assert sum(m.get_type() == "PARAM_VALUE" for m in other.messages(0.5)) == len(wire_params.TABLE)
    finally:
        other.close()


def test_observers_streams_bounded_whatever_they_ask(sitl):
    c = Client(sitl.addr)
    try:
        for msgid in (mavlink2.MAVLINK_MSG_ID_ATTITUDE, mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                      mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                      mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink2.MAVLINK_MSG_ID_SYS_STATUS):
            c.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1)    # 1 us: 1 MHz asked
        list(c.messages(0.3))
        start = time.monotonic()
        n = sum(m.get_type() != "HEARTBEAT" for m in c.messages(1.0))
        elapsed = time.monotonic() - start
        assert n <= server.STREAM_MESSAGES_PER_S * (elapsed + 0.3) + 10   # refill over the window, the bucket's rest
    finally:
        c.close()


def test_tlog_bounds_what_it_records_of_foreign_traffic(tmp_path):
    path = tmp_path / "flood.tlog"
    with running_sitl("--tlog", str(path)) as s:
        c = Client(s.addr)
        try:
            hb = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(c.enc)
            datagram = hb * (server.MAX_DATAGRAM_IN // len(hb))
            start = time.monotonic()
            for k in range(250):                                        # 2 MB of heartbeats at 2 MB/s
                c.send_raw(datagram)
                time.sleep(max(0.0, start + (k + 1) * 0.004 - time.monotonic()))
            c.heartbeat()
            c.bundle()
            elapsed = time.monotonic() - start
        finally:
            c.close()
    recorded = path.stat().st_size
    limit = (tlog.FOREIGN_BYTES_PER_S + server.PEER_ANSWER_BYTES_PER_S) * (elapsed + 2.0)
    assert recorded < limit, (recorded, limit)


def test_one_signed_frame_with_a_clock_a_day_ahead_locks_nobody_out(tmp_path):
    key = bytes(range(1, 33))
    (tmp_path / "key").write_bytes(key)
    with running_sitl("--signing-key", str(tmp_path / "key")) as s:
        early = Client(s.addr, sysid=200, key=key)
        early.enc.signing.timestamp = int((time.time() + 86400 - SIGNING_EPOCH_S) * 100_000)
        early.heartbeat()
        list(early.messages(0.3))
        late = Client(s.addr, sysid=201, key=key)     # a new stream, correctly clocked
        try:
            late.heartbeat()
            assert late.bundle(timeout_s=2.0)[3].get_signed()
            late.reset()
        finally:
            early.close()
            late.close()


def test_a_chattering_observer_is_read_at_a_bounded_rate_and_the_driver_is_not(sitl):
    driver, chatter = Client(sitl.addr), Client(sitl.addr)
    try:
        driver.reset()
        driver.step(0, C)                                  # the driver now
        chatter.heartbeat()
        chatter.bundle()
        for _ in range(400):                               # 400 heartbeats at once: each asks for a bundle
            chatter.heartbeat()
        bundles = sum(m.get_type() == "HIL_STATE_QUATERNION" for m in chatter.messages(0.5))
        assert bundles <= 2 * server.PEER_DATAGRAMS_PER_S + 5      # the burst, plus its refill
        for k in range(1, 200):                            # the driver is never rate-limited
            _alive(driver, k * DT_US)
        assert driver.drops()["peer_rate"] > 0
    finally:
        driver.close()
        chatter.close()
