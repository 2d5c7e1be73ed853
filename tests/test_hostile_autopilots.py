"""Hostile input on the autopilots' links (issue 24: #1, #2, #8): PX4's TCP link takes messages
with a payload field `id` and an infinite message interval without harm, and neither a PX4 link
nor an ArduPilot one is taken over (or its vehicle reset) by a newcomer while its autopilot lives."""
from __future__ import annotations

import math
import socket
import time

from pymavlink.dialects.v20 import common as mavlink2

from sitl.profiles.px4.link import TAKEOVER_SILENCE_S
from support.profiles import ArduPilotSitl, Px4Sitl, running
from support.px4 import FakePx4
from test_ardupilot_link import FakeArduPilot

DT_US = 4000


def _fly(px4: FakePx4, t_us: int, n: int) -> int:
    """n lock-step frames from t_us; the time of the last sensor."""
    for _ in range(n):
        px4.controls(t_us, (0.6,) * 4)
        s = px4.next_sensor()
        assert s is not None and s.time_usec == t_us + DT_US
        t_us = s.time_usec
    return t_us


def test_px4_link_takes_payload_ids_and_infinite_intervals(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4", "--px4-wait-ms", "900") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        t = px4.lock().time_usec
        px4.send(mavlink2.MAVLink_battery_status_message(93, 0, 0, 0, [0] * 10, 0, 0, 0, 0))
        px4.send(mavlink2.MAVLink_statustext_message(6, b"boom", 76, 0))
        for interval in (math.inf, math.nan, 1e30):
            px4.send(mavlink2.MAVLink_command_long_message(0, 0, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                           mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, interval,
                                                           0, 0, 0, 0, 0))
        acks = []
        while (m := px4.recv(0.5)) is not None and len(acks) < 3:   # answered at once, before any step
            if m.get_type() == "COMMAND_ACK":
                acks.append(m.result)
        assert acks == [mavlink2.MAV_RESULT_DENIED] * 3
        _fly(px4, t, 20)
        px4.close()
        log = sitl.log()
    assert "Traceback" not in log and "internal error" not in log, log


def test_px4_link_refuses_a_newcomer_while_px4_lives(tmp_path):
    with running(Px4Sitl, tmp_path, "--realtime", "4", "--px4-wait-ms", "900") as sitl:
        px4 = FakePx4(sitl.tcp_port)
        t = _fly(px4, px4.lock().time_usec, 20)
        for _ in range(5):                                  # a port scan: connect, maybe close
            scan = socket.create_connection(("127.0.0.1", sitl.tcp_port), timeout=2)
            scan.settimeout(2)
            assert scan.recv(100) == b""                    # closed at once, nothing sent
            scan.close()
        t = _fly(px4, t, 20)                                # no reset: the flight goes on
        assert t > 40 * DT_US
        time.sleep(TAKEOVER_SILENCE_S + 0.3)                # PX4 silent: a newcomer may take over
        newcomer = FakePx4(sitl.tcp_port)
        assert newcomer.next_sensor().time_usec == DT_US    # and the vehicle restarts for it
        newcomer.close()
        px4.close()
        log = sitl.log()
    assert "refused: PX4 at" in log and "replaces" in log, log


def test_ardupilot_link_refuses_a_second_source_while_the_first_lives(tmp_path):
    with running(ArduPilotSitl, tmp_path) as sitl:
        ap, other = FakeArduPilot(sitl.json_port), FakeArduPilot(sitl.json_port)
        try:
            ap.start()
            ap.run(100, (1300,) * 4)
            for _ in range(3):                                   # alternating sources: each packet refused
                assert other.exchange(0, timeout_s=0.2) is None
                t = ap.run(1, (1300,) * 4)[0]["timestamp"]
            assert t > 100 / 1200
        finally:
            ap.close()
            other.close()
        log = sitl.log()
    assert "refused: ArduPilot at" in log and "Traceback" not in log, log
