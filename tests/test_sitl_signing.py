"""MAVLink 2 signing: with --signing-key only correctly signed messages count, everything sent
is signed; unsigned and forged messages are refused and counted."""
from __future__ import annotations

import pytest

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
