"""MAVLink 2 signing: with --signing-key only correctly signed messages count, everything sent
is signed; unsigned and forged messages are refused and counted."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from support.processes import ROOT
from support.sitl import Client, running_sitl

KEY = bytes(range(1, 33))
OTHER = bytes(range(101, 133))
DT_US = 10_000


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    path = tmp_path_factory.mktemp("sign") / "key"
    path.write_bytes(KEY)
    with running_sitl("--signing-key", str(path)) as s:
        yield s


def _silent(client: Client, seconds: float = 0.5) -> bool:
    return not list(client.messages(seconds))


def test_signed_peer_steps_and_replies_are_signed(sitl):
    c = Client(sitl.addr, key=KEY)
    try:
        bundle = c.reset()
        assert all(m.get_signed() for m in bundle)
        b = c.step(0, [0.1] * 4)
        assert b[3].time_usec == DT_US and all(m.get_signed() for m in b)
    finally:
        c.close()


def test_unsigned_and_forged_refused_and_counted(sitl):
    good = Client(sitl.addr, key=KEY)
    unsigned = Client(sitl.addr)
    forged = Client(sitl.addr, key=KEY, send_key=OTHER)
    try:
        good.reset()
        good.step(0, [0.1] * 4)
        for intruder in (unsigned, forged):
            intruder.heartbeat()
            intruder.command(31010)          # a reset attempt
            intruder.controls(DT_US, [1.0] * 4)
            assert _silent(intruder)
        good.heartbeat()
        assert good.bundle()[3].time_usec == DT_US   # neither reset nor stepped
        drops = good.drops()
        assert drops.get("unsigned", 0) >= 3 and drops.get("bad_signature", 0) >= 3, drops
        assert good.step(DT_US, [0.1] * 4)[3].time_usec == 2 * DT_US
    finally:
        for c in (good, unsigned, forged):
            c.close()


def test_replayed_signed_frame_refused(sitl):
    from pymavlink.dialects.v20 import common as mavlink2
    c = Client(sitl.addr, key=KEY)
    try:
        c.reset()
        frame = mavlink2.MAVLink_command_long_message(1, 1, 31010, 0, 0, 0, 0, 0, 0, 0, 0).pack(c.enc)
        c.send_raw(frame)                     # a genuine reset
        c.wait("COMMAND_ACK")
        c.step(0, [0.1] * 4)
        c.send_raw(frame)                     # the same bytes again: an old timestamp
        c.heartbeat()
        assert c.bundle()[3].time_usec == DT_US
    finally:
        c.close()


PLAIN_PYMAVLINK = """
import sys
from pymavlink import mavutil
port, key = int(sys.argv[1]), bytes.fromhex(sys.argv[2])
conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
conn.setup_signing(key, sign_outgoing=True)
conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
got = []
while len(got) < 4 and (m := conn.recv_match(blocking=True, timeout=2.0)) is not None:
    if m.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ACTUATOR_OUTPUT_STATUS", "HIL_STATE_QUATERNION"):
        got.append(f"{m.get_type()}:{'signed' if m.get_signed() else 'unsigned'}")
print(conn.WIRE_PROTOCOL_VERSION, *got)
"""


def _plain_pymavlink(port: int, mavlink20: bool) -> list[str]:
    """mavutil's own connection and setup_signing, in a child process: mavutil picks MAVLink 1 or
    2 from the environment variable MAVLINK20 when it is imported."""
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    if mavlink20:
        env["MAVLINK20"] = "1"
    out = subprocess.run([sys.executable, "-c", PLAIN_PYMAVLINK, str(port), KEY.hex()], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_plain_pymavlink_client_signs_with_mavlink20_set(sitl):
    words = _plain_pymavlink(sitl.port, mavlink20=True)
    assert words == ["2.0", "LOCAL_POSITION_NED:signed", "ATTITUDE_QUATERNION:signed",
                     "ACTUATOR_OUTPUT_STATUS:signed", "HIL_STATE_QUATERNION:signed"]


def test_plain_pymavlink_client_without_mavlink20_is_refused(sitl):
    before = _drops(sitl).get("unsigned", 0)
    assert _plain_pymavlink(sitl.port, mavlink20=False) == ["1.0"]   # MAVLink 1 cannot sign: no answer
    assert _drops(sitl).get("unsigned", 0) > before


def _drops(sitl) -> dict[str, int]:
    c = Client(sitl.addr, key=KEY)
    try:
        return c.drops()
    finally:
        c.close()
