"""Pieces of the SITL without sockets: the encoder against pymavlink, the projection, the
lock-step rule."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl import bundle
from sitl.core import HEALTH, SENSORS, VehicleCore
from sitl.gcs_stream import GcsStream
from sitl.geo import EARTH_RADIUS_M, Home, MapProjection
from sitl.lockstep import LockStep, Verdict
from sitl.mavio import Decoder, Encoder
from support.sitl import SocketStub, setup_signing
from sitl.telemetry import NullTelemetry
from vehicle import Params


def _messages():
    core = VehicleCore(Params(), Home(), 1, NullTelemetry())
    core.step((3.0, 3.0, 3.0, 3.0))
    read = mavlink2.MAVLink_param_request_read_message(1, 1, b"SIM_MASS", -1)
    interval = mavlink2.MAVLink_command_long_message(1, 1, 511, 0, 30, 1e5, 0, 0, 0, 0, 0)
    return [*bundle.state_bundle(core.state()), *(core.message(i) for i in (0, 1, 30, 33, 148)), core.statustext("hello"),
            *core.handle(read, GcsStream(0.0)), *core.handle(interval, GcsStream(0.0))]


@pytest.mark.parametrize("key", [None, bytes(range(32))])
def test_encoder_writes_what_pymavlink_writes(key):
    enc = Encoder(7, 1, key)
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    setup_signing(mav, key, sign_outgoing=True)
    mav.signing.timestamp = enc.signing.timestamp
    for _ in range(2):
        for m in _messages():
            assert enc.encode(m) == m.pack(mav), m.get_type()
            mav.seq = (mav.seq + 1) & 0xFF


@pytest.mark.parametrize("key", [None, bytes(range(32))])
def test_the_packed_bundle_is_framed_as_pymavlink_frames_its_messages(key):
    """The hot path (bundle.packed_bundle, Encoder) gives pymavlink's bytes for any state: random
    ones over ranges that saturate the integer fields, NaN included, signed and unsigned."""
    import random
    from types import SimpleNamespace
    rng = random.Random(5)
    enc = Encoder(7, 1, key)
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    setup_signing(mav, key, sign_outgoing=True)
    mav.signing.timestamp = enc.signing.timestamp
    home = Home()
    vec = lambda n, r: tuple(rng.uniform(-r, r) for _ in range(n))
    for i in range(300):
        sim = SimpleNamespace(t_us=rng.randrange(2 ** 40), pos_enu_m=vec(3, 10 ** rng.uniform(-3, 6)),
                              vel_enu_mps=vec(3, 10 ** rng.uniform(-3, 3)), quat_wxyz_enu_flu=vec(4, 1.0),
                              rates_radps_flu=vec(3, 30.0), specific_force_flu=vec(3, 10 ** rng.uniform(-2, 3)),
                              volts_v=vec(4, 20.0), rotor_radps=vec(4, 1500.0), euler_rad=vec(3, 3.0))
        if i % 50 == 0:
            sim.vel_enu_mps = (math.nan, 1.0, 2.0)
        state = bundle.VehicleState(sim, home, home.projection)
        for packed, message in zip(bundle.packed_bundle(state), bundle.state_bundle(state)):
            assert enc.encode(packed) == message.pack(mav), message.get_type()
            mav.seq = (mav.seq + 1) & 0xFF


@pytest.mark.parametrize("lim", [bundle.I16, bundle.I32, bundle.U16])
def test_saturate_array_is_saturate_elementwise(lim):
    """The batch core's integer fields (bundle.saturate_array) round and saturate as one
    vehicle's (bundle.saturate): half-integers to even, the bounds and just past them, NaN to 0,
    the infinities to the bounds."""
    import numpy as np
    lo, hi = lim
    x = np.concatenate([np.random.default_rng(3).normal(0.0, 1.5 * hi, 5000), np.arange(-4.0, 4.0, 0.25),
                        [math.nan, math.inf, -math.inf, lo, hi, lo - 0.5, lo + 0.5, hi - 0.5, hi + 0.5,
                         lo + 0.49, hi - 0.51]])
    assert bundle.saturate_array(x, lim).tolist() == [float(bundle.saturate(float(v), lim)) for v in x]


def test_the_core_sends_the_bundle_of_its_state_packed_once_a_frame():
    core = VehicleCore(Params(), Home(), 1, NullTelemetry())
    first = core.bundle()
    assert core.bundle() is first                       # a resend packs nothing
    core.step((3.0,) * 4)
    assert [msg_id for msg_id, _, _ in core.bundle()] == [m.id for m in bundle.state_bundle(core.state())]
    assert core.bundle() is not first


def test_the_controls_are_decoded_as_pymavlink_decodes_them():
    """Decoder's direct path for one unsigned HIL_ACTUATOR_CONTROLS per datagram gives pymavlink's
    message (fields, header, bytes); every other datagram goes through pymavlink's parser."""
    import random
    rng = random.Random(9)
    ours, theirs = Decoder(), mavlink2.MAVLink(None)
    for i in range(400):
        mav = mavlink2.MAVLink(None, srcSystem=rng.randrange(1, 256), srcComponent=rng.randrange(256))
        mav.seq = rng.randrange(256)
        controls = [rng.choice((0.0, rng.uniform(-2, 2), float("nan"))) for _ in range(16)]
        msg = mavlink2.MAVLink_hil_actuator_controls_message(
            time_usec=rng.randrange(2 ** 64), controls=controls, mode=rng.randrange(256) * (i % 3 == 0),
            flags=rng.randrange(2 ** 64) * (i % 2))
        frame = msg.pack(mav)
        got, = ours.decode(frame)
        want, = theirs.parse_buffer(frame)
        assert str(got.to_dict()) == str(want.to_dict())           # NaN == NaN as text
        assert sorted(vars(got)) == sorted(vars(want)) and sorted(vars(got.get_header())) == sorted(vars(want.get_header()))
        assert (got.get_header().__dict__, got.get_msgbuf(), got.get_payload(), got.get_crc(), got.get_signed()) == \
            (want.get_header().__dict__, want.get_msgbuf(), want.get_payload(), want.get_crc(), want.get_signed())
        time_usec, values, sysid = ours.controls(frame)            # the hot path's fields alone
        assert (time_usec, str(list(values)), sysid) == (want.time_usec, str(want.controls), want.get_srcSystem())
    frame = bytearray(frame)
    frame[-1] ^= 1                                                  # a bad CRC is pymavlink's to drop
    assert ours.controls(bytes(frame)) is None
    assert ours.decode(bytes(frame)) == [] and ours.drops["bad_crc"] == 1
    assert Decoder(b"k" * 32).controls(frame) is None, "with signing on, every frame is pymavlink's"


def test_the_drivers_controls_on_the_hot_path_do_what_the_parsed_message_does():
    """A link without a tlog reads its driver's controls without building the message
    (UdpLink's hot path); one with a tlog parses every message. The same datagrams (steps, a
    repeat, controls for the wrong time) give the same states, answers and counts."""
    from sitl.server import UdpLink

    class Tlog:
        def write(self, data, foreign=False):
            pass

    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    dt_us = round(Params().integration.dt_s * 1e6)
    datagrams = [mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)]
    for t_us, c in ((0, 0.5), (dt_us, 0.6), (dt_us, 0.6), (5 * dt_us, 0.7), (2 * dt_us, float("nan")),
                    (2 * dt_us, 0.55)):
        datagrams.append(mavlink2.MAVLink_hil_actuator_controls_message(t_us, [c] * 4 + [0.0] * 12, 0, 0).pack(mav))
    runs = []
    for tlog in (None, Tlog()):
        core, sock = VehicleCore(Params(), Home(), 1, NullTelemetry()), SocketStub()
        link = UdpLink(core, sock, tlog=tlog, clock=lambda: 5.0)
        for data in datagrams:
            link.on_datagram(data, ("127.0.0.1", 5000), 5.0)
        runs.append((core.sim.state, core.sim.k, sock.sent, dict(link.stats), dict(core.drops)))
    assert runs[0] == runs[1]
    assert runs[0][1] == 3 and runs[0][3]["rejected"] == 2 and runs[0][3]["resends"] == 1


def test_types_of_the_encoded_messages():
    types = [m.get_type() for m in _messages()]
    assert types[-3:] == ["STATUSTEXT", "PARAM_VALUE", "COMMAND_ACK"]


def test_sys_status_claims_what_the_vehicle_has_and_no_fence():
    status = VehicleCore(Params(), Home(), 1, NullTelemetry()).message(mavlink2.MAVLINK_MSG_ID_SYS_STATUS)
    assert status.onboard_control_sensors_present == status.onboard_control_sensors_enabled == SENSORS
    assert status.onboard_control_sensors_health == HEALTH
    assert not SENSORS & mavlink2.MAV_SYS_STATUS_GEOFENCE and HEALTH & mavlink2.MAV_SYS_STATUS_GEOFENCE


def _ftp_request(seq: int, opcode: int, target_component: int = 1):
    payload = [seq & 0xFF, seq >> 8, 7, opcode, 3, 0, 0, 0, 0, 0, 0, 0, *b"/x"]
    return mavlink2.MAVLink_file_transfer_protocol_message(0, 1, target_component, payload + [0] * (251 - len(payload)))


@pytest.mark.parametrize("opcode, reply, error", [
    (mavlink2.MAV_FTP_OPCODE_OPENFILERO, mavlink2.MAV_FTP_OPCODE_NAK, mavlink2.MAV_FTP_ERR_FILENOTFOUND),
    (mavlink2.MAV_FTP_OPCODE_LISTDIRECTORY, mavlink2.MAV_FTP_OPCODE_NAK, mavlink2.MAV_FTP_ERR_FILENOTFOUND),
    (mavlink2.MAV_FTP_OPCODE_CREATEFILE, mavlink2.MAV_FTP_OPCODE_NAK, mavlink2.MAV_FTP_ERR_UNKNOWNCOMMAND),
    (mavlink2.MAV_FTP_OPCODE_TERMINATESESSION, mavlink2.MAV_FTP_OPCODE_ACK, None),
])
def test_ftp_is_refused_at_once(opcode, reply, error):
    core = VehicleCore(Params(), Home(), 1, NullTelemetry())
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    (request,) = mavlink2.MAVLink(None).parse_buffer(_ftp_request(0x1FF, opcode).pack(mav))
    (answer,) = core.handle(request, GcsStream(0.0))
    assert (answer.target_system, answer.target_component) == (255, 190)
    p = answer.payload
    assert (p[0] | p[1] << 8, p[2], p[3], p[5]) == (0x200, 7, reply, opcode)   # seq + 1, session, opcode, req
    assert list(p[12:12 + p[4]]) == ([] if error is None else [error])
    assert core.handle(_ftp_request(0, opcode, target_component=42), GcsStream(0.0)) == []


def test_decoder_counts_and_survives():
    dec = Decoder()
    frame = mavlink2.MAVLink_heartbeat_message(1, 2, 3, 4, 5, 3).pack(mavlink2.MAVLink(None, 1, 1))
    assert [m.get_type() for m in dec.decode(frame + frame)] == ["HEARTBEAT", "HEARTBEAT"]
    assert dec.decode(frame[:-3]) == [] and dec.drops["truncated"] == 1
    assert [m.get_type() for m in dec.decode(b"\x00\x01" + frame)] == ["HEARTBEAT"]
    assert dec.drops["garbage"] == 1


def test_projection_small_offsets_and_round_trip():
    p = MapProjection(47.397742, 8.545594)
    lat, lon = p.reproject(100.0, 0.0)   # 100 m north: 100 / R rad of latitude
    assert lat - 47.397742 == pytest.approx(math.degrees(100.0 / EARTH_RADIUS_M), rel=1e-6)
    assert lon == pytest.approx(8.545594, abs=1e-12)
    lat, lon = p.reproject(0.0, 100.0)   # 100 m east: 100 / (R cos lat) rad of longitude, to first order
    assert lon - 8.545594 == pytest.approx(math.degrees(100.0 / (EARTH_RADIUS_M * math.cos(math.radians(47.397742)))),
                                           rel=1e-6)
    for x, y in ((1234.5, -987.6), (-5.0, 20000.0)):
        assert p.project(*p.reproject(x, y)) == pytest.approx((x, y), abs=1e-6)
    assert p.reproject(0.0, 0.0) == (47.397742, 8.545594)


def test_lockstep_rule():
    ls = LockStep()
    c = [0.5] * 4
    assert ls.judge("a", 0, c, 0, None).verdict is Verdict.STEP and ls.driver == "a"
    assert ls.judge("a", 0, c, 10, 0).verdict is Verdict.RESEND
    assert ls.judge("a", 20, c, 10, 0).verdict is Verdict.REJECT
    assert ls.judge("b", 10, c, 10, 0).verdict is Verdict.REJECT
    assert ls.judge("a", 10, [0.5, math.nan, 0.5, 0.5], 10, 0).verdict is Verdict.REJECT
    ls.reset()
    assert ls.judge("b", 0, c, 0, None).verdict is Verdict.STEP and ls.driver == "b"


def test_the_drivers_role_lapses_after_lapse_s_without_a_step_or_reset():
    clock = [0.0]
    ls = LockStep(lapse_s=5.0, clock=lambda: clock[0])
    c = [0.5] * 4
    assert ls.judge("a", 0, c, 0, None).verdict is Verdict.STEP
    clock[0] = 4.9
    refused = ls.judge("b", 10, c, 10, 0)
    assert refused.verdict is Verdict.REJECT and refused.by == "a" and ls.holder("b") == "a"
    assert ls.holder("a") is None                         # the driver itself is never held off
    clock[0] = 5.0                                        # 5 s since a's last step: lapsed
    assert ls.holder("b") is None and ls.driver == "a"    # still a's until another comes
    assert ls.judge("a", 10, c, 10, 0).verdict is Verdict.STEP   # alone, a pause loses nothing
    clock[0] = 9.0
    assert ls.judge("b", 20, c, 20, 10).by == "a"
    clock[0] = 10.0
    assert ls.judge("b", 20, c, 20, 10).verdict is Verdict.STEP and ls.driver == "b"
    assert ls.judge("a", 20, c, 30, 20).by == "b"         # the old driver's repeat is refused, no resend
    ls.claim("a")                                         # a reset by a (the link checked holder first)
    assert ls.holder("b") == "a" and not ls.release("b") and ls.release("a") and ls.holder("b") is None


class RecordingTelemetry:
    def __init__(self):
        self.calls = []

    def frame(self, sim):
        self.calls.append(("frame", sim.t_us))

    def event(self, kind, text):
        self.calls.append(("event", kind))

    def params(self, values):
        self.calls.append(("params", values["SIM_MASS"]))

    def close(self):
        self.calls.append(("close",))


def test_telemetry_hook_sees_frames_resets_events_and_params():
    tel = RecordingTelemetry()
    core = VehicleCore(Params(), Home(), 1, tel)
    assert tel.calls == [("params", 0.468), ("frame", 0)]
    tel.calls.clear()
    core.step((1.0,) * 4)
    core.step((1.0,) * 4)
    assert tel.calls == [("frame", 10_000), ("frame", 20_000)]
    tel.calls.clear()
    stream = None
    set_mass = mavlink2.MAVLink_param_set_message(1, 1, b"SIM_MASS", 0.5, mavlink2.MAV_PARAM_TYPE_REAL32)
    core.handle(set_mass, stream)
    bad = mavlink2.MAVLink_param_set_message(1, 1, b"SIM_MASS", -3.0, mavlink2.MAV_PARAM_TYPE_REAL32)
    core.handle(bad, stream)
    reset = mavlink2.MAVLink_command_long_message(1, 1, 31010, 0, 0, 0, 0, 0, 0, 0, 0)
    replies = core.handle(reset, stream)
    assert [m.get_type() for m in replies] == ["COMMAND_ACK", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION",
                                               "ACTUATOR_OUTPUT_STATUS", "HIL_STATE_QUATERNION"]
    assert tel.calls == [("params", 0.5), ("event", "rejected"), ("frame", 0), ("event", "reset")]


def test_decoder_never_raises_on_mutated_frames():
    import random
    rng = random.Random(1)
    enc = Encoder(1, 1)
    frames = [enc.encode(m) for m in _messages()]
    dec = Decoder()
    passed = 0
    for _ in range(3000):
        f = bytearray(rng.choice(frames))
        for _ in range(rng.randrange(1, 4)):
            f[rng.randrange(len(f))] = rng.randrange(256)
        if rng.random() < 0.3:
            f = f[:rng.randrange(len(f))]
        passed += len(dec.decode(bytes(f)))
    assert sum(dec.drops.values()) > 2500 and passed < 500


def test_a_profile_asks_the_core_for_its_vehicle_once_and_keeps_it_over_resets():
    """VehicleCore.require: the profile's vehicle now (PARAM_VALUE, telemetry) and after every
    reset, whatever reset-time parameters a ground station set meanwhile."""
    from sitl.profiles.px4.profile import px4_vehicle
    tel = RecordingTelemetry()
    core = VehicleCore(Params(), Home(), 1, tel)
    tel.calls.clear()
    core.require(px4_vehicle)
    assert core.requested == px4_vehicle(Params()) and tel.calls == [("params", 0.468)]
    plus = mavlink2.MAVLink_param_set_message(1, 1, b"SIM_FRAME", 0.0, mavlink2.MAV_PARAM_TYPE_REAL32)
    assert core.handle(plus, None)[0].param_value == 0.0          # accepted: it acts at the next reset
    core.reset()
    assert core.sim.params.airframe.frame == core.requested.airframe.frame == "x"
    assert core.sim.params.integration.dt_s == 0.004


def test_readers_call_the_handlers_of_the_readable_sockets_only():
    import socket

    from sitl.datagrams import Readers
    readers, called = Readers(), []
    pairs = [socket.socketpair() for _ in range(3)]
    try:
        for i, (a, _) in enumerate(pairs):
            readers.register(a, lambda i=i: called.append(i))
        assert readers.ready(0.0) == []                         # nothing written: none ready, no wait
        pairs[2][1].send(b"x")
        pairs[0][1].send(b"x")
        for handler in readers.ready(1.0):
            handler()
        assert sorted(called) == [0, 2]
        readers.unregister(pairs[0][0])                          # still readable, no longer asked
        called.clear()
        for handler in readers.ready(0.0):
            handler()
        assert called == [2]
    finally:
        readers.close()
        for a, b in pairs:
            a.close()
            b.close()
