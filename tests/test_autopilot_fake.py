"""The autopilot client's link against the fake autopilot of tests/support/autopilot.py: the
autopilot identified, modes packed, arm / take-off / land, refusals in the autopilot's words,
bounded silence, addresses."""
from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_scripts.autopilot import link, modes
from support.autopilot import FakeAutopilot


@pytest.fixture
def fake():
    with FakeAutopilot() as f:
        yield f


def test_connect_identifies_the_autopilot(fake):
    with link.Autopilot(fake.address, timeout_s=0.3) as ap:
        assert ap.connect(timeout_s=3) == "ArduPilot"
        assert ap.system == 1 and ap.custom_mode == 5


def test_px4_modes_are_packed_as_px4_does():
    with FakeAutopilot(autopilot=modes.PX4) as fake, link.Autopilot(fake.address, timeout_s=0.3) as ap:
        assert ap.connect(timeout_s=3) == "PX4"
        with pytest.raises(link.Refused, match="mode offboard refused: MAV_RESULT_TEMPORARILY_REJECTED"):
            ap.set_mode("offboard")  # no setpoints stream yet
        ap.conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0, *[0.0] * 11)
        # one socket to another on loopback: the setpoint arrives before the command that follows it
        ap.set_mode("offboard")
        assert fake.mode == 6 << 16
        ap.set_mode("mission")
        assert fake.mode == 4 << 16 | 4 << 24


@pytest.mark.parametrize("autopilot", [modes.PX4, modes.ARDUPILOT])
def test_arm_takeoff_land_and_the_landed_state(autopilot):
    with FakeAutopilot(autopilot=autopilot) as fake, link.Autopilot(fake.address, timeout_s=0.3) as ap:
        ap.connect(timeout_s=3)
        ap.set_mode("takeoff")
        ap.arm()
        ap.takeoff(1.0, fake.home[2])  # PX4 reads an altitude above sea level, ArduCopter above home
        ap.wait(lambda m: fake.pos[2] < -0.99, 5, "altitude")
        assert fake.target[2] == pytest.approx(-1.0)
        ap.land()
        ap.wait_landed(5)
        assert not ap.armed


def test_a_refusal_carries_the_autopilots_words():
    with FakeAutopilot(refuse_arm="PreArm: Need Position Estimate") as fake, \
            link.Autopilot(fake.address, timeout_s=0.3) as ap:
        ap.connect(timeout_s=3)
        with pytest.raises(link.Refused, match="MAV_RESULT_DENIED.*Need Position Estimate"):
            ap.arm()
        with pytest.raises(link.Refused):
            ap.arm_when_ready(timeout_s=0.1)


def test_an_unsupported_command_is_refused_by_name(fake):
    with link.Autopilot(fake.address, timeout_s=0.3) as ap:
        ap.connect(timeout_s=3)
        with pytest.raises(link.Refused, match="MAV_CMD_DO_SET_HOME refused: MAV_RESULT_UNSUPPORTED"):
            ap.command(mavlink.MAV_CMD_DO_SET_HOME)


def test_silence_is_a_bounded_no_answer():
    with FakeAutopilot(silent=True) as fake, link.Autopilot(fake.address, timeout_s=0.1) as ap:
        t0 = time.monotonic()
        with pytest.raises(link.NoAnswer, match="no HEARTBEAT"):
            ap.connect(timeout_s=0.5)
        assert time.monotonic() - t0 < 1.5


def test_addresses():
    assert link.connection_string("udp:127.0.0.1:18570") == "udpout:127.0.0.1:18570"
    assert link.connection_string("tcp:127.0.0.1:5760") == "tcp:127.0.0.1:5760"
    with pytest.raises(ValueError, match="bad autopilot address"):
        link.connection_string("serial:/dev/ttyUSB0")
