"""The scripted swarm (docs/swarm.md): where each member flies, the wire of many members, and
3-member swarms flown closed loop through real SITL processes, as a user runs them: the circle on
the fleet the command starts (`python -m sitl --fleet FILE`), the line on three separate SITLs
already running (--connect)."""
import json
import math
import socket
import threading

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc

from gcs_scripts.__main__ import main
from gcs_scripts.client import LockstepClient, NoAnswer, Rejected
from gcs_scripts.control import loader
from gcs_scripts.swarm import codec, flight
from gcs_scripts.swarm.formation import formation
from gcs_scripts.swarm.groups import GroupedLink, group_slices
from gcs_scripts.swarm.link import SwarmLink
from gcs_scripts.swarm.sitls import FleetSitl, SeparateSitls
from support.processes import port_free
from wire import bundle as wire_bundle

MEMBERS = 3
FRAMES = 150


def _free_instance(n: int, last: int = 97) -> int:
    """An instance K whose udp ports 14560+K..K+n-1 are free now (the SITLs bind them), from the
    top of 40..last down (separate SITLs: up to instance 99; a fleet's members: 999)."""
    for k in range(last - n, 40, -n):
        if all(port_free(14560 + k + i, socket.SOCK_DGRAM) for i in range(n)):
            return k
    pytest.skip(f"no free block of udp ports 14600..{14560 + last}")


def test_the_circle_phase_shifts_the_members_and_the_line_puts_them_abreast():
    circle = formation("circle", 4, 2.0)
    start = circle.world(circle.reference.derivatives([0.0]))[0, 0]           # (3, N) ENU
    phase = np.arctan2(start[1], start[0])
    assert np.allclose(np.unwrap(phase), 2 * math.pi * np.arange(4) / 4)
    assert np.allclose(np.hypot(start[0], start[1]), circle.reference.radius_m)
    local = circle.local(circle.reference.derivatives([0.0, 3.0]))
    assert np.allclose(local[0, 0, :2], 0.0)                                   # each starts at its home
    speeds = np.linalg.norm(local[1], axis=1)                                  # (K, N): one speed for all
    assert np.allclose(speeds, speeds[:, :1])
    line = formation("line", 3, 2.5)
    assert np.allclose(line.offsets_ne_m, [[0.0, 0.0], [2.5, 0.0], [5.0, 0.0]])   # north of each other
    d = line.world(line.reference.derivatives(np.linspace(0.0, 14.0, 8)))   # (5, K, 3, N)
    assert np.allclose(d[1:], d[1:, :, :, :1])                    # the same velocity .. snap for all
    assert np.allclose(d[0] - d[0, :, :, :1], np.array([0.0, 2.5, 0.0])[None, :, None] * np.arange(3))


def _bundle_datagram(t_us: int, vz_mps: float = 0.0, last_radps: float = 89.3, sysid: int = 7,
                     rotors: int = 4) -> bytes:
    """A member's bundle as a SITL sends it (pymavlink packs it: trailing zeros cut, so vz 0 and a
    last rotor at rest make their frames shorter)."""
    sitl = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    volts, speeds = [2.1, 2.2, 2.3, 2.0, 2.4, 2.5][:rotors], [93.7, 98.1, 102.6, 95.0, 96.0, last_radps][-rotors:]
    active, actuator = wire_bundle.actuator_outputs(volts, speeds)
    msgs = [sitl.local_position_ned_encode(t_us // 1000, 0.5, -1.25, -1.2, 0.3, 0.0, vz_mps),
            sitl.attitude_quaternion_encode(t_us // 1000, 0.99875, 0.04995, 2.5e-5, -1e-6, -0.0038, 0.004, -3.7e-4,
                                            [0.0] * 4),
            sitl.actuator_output_status_encode(t_us, active, actuator),
            sitl.hil_state_quaternion_encode(t_us, [0.99875, 0.04995, 2.5e-5, -1e-6], -0.0038, 0.004, -3.7e-4,
                                             473977420, 85455940, 489200, 30, 0, -1, 30, 30, 1, -2, -1001)]
    return b"".join(m.pack(sitl) for m in msgs)


def _wire_decoded(datagram: bytes) -> wire_bundle.Bundle:
    parsed = mavlink.MAVLink(None).parse_buffer(datagram)
    return wire_bundle.decode({m.get_type(): m for m in parsed[:3]}, parsed[3])


FIELDS = ("pos_enu_m", "vel_enu_mps", "quat_wxyz_enu_flu", "rates_radps_flu", "volts_v", "rotor_radps",
          "accel_flu_mps2")


def test_the_crcs_and_the_encoder_are_pymavlinks():
    long_row = np.frombuffer(bytes(range(256)) + bytes(range(9)), np.uint8)[None]       # the longest a CRC covers
    assert codec.crcs(long_row).tolist() == [x25crc(long_row.tobytes()).crc]
    rows = np.random.default_rng(0).integers(0, 256, (5, 77), dtype=np.uint8)
    assert codec.crcs(rows).tolist() == [x25crc(r.tobytes()).crc for r in rows]
    assert codec.crcs(rows[:, 3:40], 185).tolist() == [x25crc(r[3:40].tobytes() + bytes((185,))).crc for r in rows]
    # members 0, 2 of one payload length, member 1 shorter (its last control 0: the zeros are cut)
    controls = np.array([[0.1, 0.3, 0.2], [0.25, 0.3, 0.2], [0.5, 0.3, 0.2], [0.75, 0.0, 0.2]], dtype=np.float32)
    encoder = codec.ControlsEncoder(3)
    mav = mavlink.MAVLink(None, srcSystem=codec.SOURCE_SYSTEM, srcComponent=codec.SOURCE_COMPONENT)
    for seq in range(2):                                              # each frame's sequence number
        frames = [b""] * 3
        for members, block in encoder.blocks(30000 + seq, controls):
            for i, row in zip(members.tolist(), block):
                frames[i] = row.tobytes()
        for i in range(3):
            mav.seq = seq
            want = mav.hil_actuator_controls_encode(30000 + seq, [*controls[:, i], *[0.0] * 12], 0, 0).pack(mav)
            assert frames[i] == want, i
    assert len(frames[1]) < len(frames[0]) == len(frames[2])


def test_the_decoder_reads_wire_bundles_of_any_payload_lengths_and_rejects_the_rest():
    t_us = 123450000
    datagram = _bundle_datagram(t_us)
    shorter = _bundle_datagram(t_us, vz_mps=0.0, last_radps=0.0, sysid=9)    # other payload lengths, one length
    longer = _bundle_datagram(t_us, vz_mps=-0.01)
    assert len(datagram) > len(shorter) and len(longer) > len(datagram)
    bad_crc = datagram[:-1] + bytes((datagram[-1] ^ 1,))
    foreign = mavlink.MAVLink(None, srcSystem=7).heartbeat_encode(6, 8, 0, 0, 0).pack(mavlink.MAVLink(None))
    cases = [datagram, shorter, longer, datagram[:-1], datagram + datagram[:40], bad_crc, None, foreign,
             _bundle_datagram(t_us + 10000), b"\xfd"]
    decoder = codec.BundleDecoder(len(cases))
    ok = decoder.load(cases, t_us)
    assert ok.tolist() == [True, True, True] + [False] * 7
    assert decoder.sysid[:3].tolist() == [7, 9, 7] and decoder.t_us[:4].tolist() == [t_us, t_us, t_us, -1]
    got = decoder.bundles(t_us)
    for i, d in enumerate(cases[:3]):
        want = _wire_decoded(d)
        for field in FIELDS:
            assert tuple(float(a[i]) for a in getattr(got, field)) == tuple(getattr(want, field)), (i, field)
    # the same, all of one layout (the joined datagrams read as one block), and of any time
    same = codec.BundleDecoder(3)
    assert same.load([datagram, _bundle_datagram(t_us + 10000), datagram], None).all()
    assert same.t_us.tolist() == [t_us, t_us + 10000, t_us]
    second = datagram[1] + codec.FRAME_OVERHEAD                              # where frame 2 starts
    flagged = datagram[:second + 2] + b"\x01" + datagram[second + 3:]        # frame 2 signed: the same length
    assert len(flagged) == len(datagram) and flagged[second] == codec.MAGIC_V2
    assert same.load([datagram, flagged, datagram], t_us).tolist() == [True, False, True]
    assert same.load([datagram, _bundle_datagram(t_us, rotors=6), datagram], t_us).all()
    with pytest.raises(ValueError, match=r"different rotor counts \[4, 6\]"):
        same.bundles(t_us)
    assert codec.BundleDecoder(2).load([datagram, datagram], t_us).all()


class _FakeMembers:
    """Two members on loopback sockets, answered from a thread: a HEARTBEAT with the bundle of
    t = 0; HIL_ACTUATOR_CONTROLS of t with, for member 0, first a datagram from a stranger to
    the link, a HEARTBEAT, `stale` bundles of t (stale), one of t + 10 ms with a bad CRC, then the
    right one; member 1 answers the right one only, of other payload lengths."""

    def __init__(self, stale: int = 1):
        self.stale = stale
        self.socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
        self.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for s in (*self.socks, self.stranger):
            s.bind(("127.0.0.1", 0))
            s.settimeout(5.0)
        self.addresses = [s.getsockname() for s in self.socks]
        self.sent: list[bytes] = []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        heartbeat = mavlink.MAVLink(None, srcSystem=7).heartbeat_encode(6, 8, 0, 0, 0).pack(mavlink.MAVLink(None))
        for request in range(2):                                  # the HEARTBEAT, then one frame
            t_us = 10000 * request
            for i, sock in enumerate(self.socks):
                _, link = sock.recvfrom(65535)
                good = _bundle_datagram(t_us, vz_mps=-0.01 * i, sysid=7 + i)
                replies = [good]
                if request and i == 0:
                    self.stranger.sendto(good, link)
                    stale, bad = _bundle_datagram(t_us - 10000), bytearray(good)
                    bad[-1] ^= 1
                    replies = [heartbeat, *[stale] * self.stale, bytes(bad), good]
                for r in replies:
                    sock.sendto(r, link)
                self.sent.append(good)

    def close(self) -> None:
        self.thread.join(timeout=5.0)
        for s in (*self.socks, self.stranger):
            s.close()


@pytest.mark.parametrize("batched", [True, False], ids=["sendmmsg", "one-by-one"])
def test_the_link_takes_each_members_bundle_past_strangers_heartbeats_stale_and_broken_datagrams(batched):
    members = _FakeMembers()
    try:
        with SwarmLink(members.addresses, timeout_s=2.0, retries=2, batched=batched) as link:
            assert link.connect().tolist() == [0, 0] and link.sysids.tolist() == [7, 8]
            got = link.step(np.full((4, 2), 0.5, dtype=np.float32), 10000)
            assert (link.foreign, link.rejected, link.resent) == (1, 2, 0)
        for i, sent in enumerate(members.sent[2:]):
            want = _wire_decoded(sent)
            for field in FIELDS:
                assert tuple(float(a[i]) for a in getattr(got, field)) == tuple(getattr(want, field)), (i, field)
    finally:
        members.close()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        with SwarmLink([silent.getsockname()], timeout_s=0.05, retries=2, batched=batched) as link:
            with pytest.raises(NoAnswer, match=r"1 of 1 members did not answer a HEARTBEAT .* within 2 tries"):
                link.connect()
            assert link.resent == 1


def test_a_flood_of_stale_bundles_past_the_receive_slots_still_ends_in_the_right_one():
    """200 stale bundles from member 0 fill the link's 2 N + 64 receive slots over and over (its
    kept datagrams move to the front, the oldest dropped): the right bundle still comes through."""
    members = _FakeMembers(stale=200)
    try:
        with SwarmLink(members.addresses, timeout_s=2.0, retries=2) as link:
            link.connect()
            got = link.step(np.full((4, 2), 0.5, dtype=np.float32), 10000)
            assert link.resent == 0 and 2 <= link.rejected <= 201
        for i, sent in enumerate(members.sent[2:]):
            want = _wire_decoded(sent)
            assert tuple(float(a[i]) for a in got.pos_enu_m) == tuple(want.pos_enu_m), i
    finally:
        members.close()


def test_a_frame_is_sent_then_collected_once():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as member:
        member.bind(("127.0.0.1", 0))
        with SwarmLink([member.getsockname()], timeout_s=0.05, retries=1) as link:
            with pytest.raises(RuntimeError, match=r"send\(\) before collect\(\)"):
                link.collect()
            link.send(np.full((4, 1), 0.5, dtype=np.float32), 10000)
            assert len(member.recv(65535)) > 0                        # the command went at send()
            with pytest.raises(RuntimeError, match=r"collect\(\) before the next send\(\)"):
                link.send(np.full((4, 1), 0.5, dtype=np.float32), 10000)
            with pytest.raises(NoAnswer, match=r"member 0 \(udp:127\.0\.0\.1:\d+\) first"):
                link.collect()                                        # a silent member: its retries end


def test_groups_are_contiguous_and_even():
    assert group_slices(7, 3) == [slice(0, 2), slice(2, 4), slice(4, 7)]
    assert group_slices(1000, 2) == [slice(0, 500), slice(500, 1000)]
    assert group_slices(3, 1) == [slice(0, 3)]
    for groups in (0, 4):
        with pytest.raises(ValueError, match="1 to 3 groups"):
            group_slices(3, groups)


def test_members_in_groups_fly_the_bits_of_one_group_in_the_wind():
    """One fleet of 5 members flown in 1, 2 and 5 groups (a link, a socket and a controller each,
    pipelined with the fleet), then in 1 again: the same positions bit for bit; a group's link
    names its members by their number in the swarm."""
    f = formation("circle", 5, 2.0)
    flown = {}
    with FleetSitl(_free_instance(5, 999), f.offsets_ne_m) as sitl:
        for groups in (1, 2, 5, 1):
            with GroupedLink(sitl.addresses, groups, timeout_s=2.0) as link:
                assert [s.stop - s.start for s in link.slices] == {1: [5], 2: [2, 3], 5: [1] * 5}[groups]
                assert link.name(3) == f"member 3 (udp:{sitl.addresses[3][0]}:{sitl.addresses[3][1]})"
                got = flight.fly(f, link, loader.controller_class(loader.DEFAULT), True, 11, 80)
            assert got.error is None and len(got.t_s) == 81
            flown.setdefault(groups, []).append(got)
    one = flown[1][0].pos_local_enu_m
    assert np.abs(one[-1] - one[0]).max() > 0.01                       # they moved
    for groups, flights in flown.items():
        for got in flights:
            assert got.pos_local_enu_m.tobytes() == one.tobytes(), groups


@pytest.fixture(scope="module")
def running_fleet():
    """Three members running before the test, as separate SITLs at the line's homes 1.5 m apart."""
    with SeparateSitls(_free_instance(MEMBERS), formation("line", MEMBERS, 1.5).offsets_ne_m) as sitls:
        yield sitls


def _fly(tmp_path, capsys, scenario: str, *extra: str) -> dict:
    out = tmp_path / scenario
    where = () if "--connect" in extra else ("--instance", str(_free_instance(MEMBERS)))
    assert main(["swarm", scenario, "--fleet", str(MEMBERS), "--frames", str(FRAMES), *where,
                 "--out", str(out), *extra]) == 0
    printed = capsys.readouterr().out
    assert "minimum separation between any two members" in printed
    case = "wind" if "--wind" in extra else "no_wind"
    assert (out / f"swarm_{scenario}_{case}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = np.loadtxt(out / f"swarm_{scenario}_{case}_members.csv", delimiter=",", skiprows=1, ndmin=2)
    assert rows.shape == (MEMBERS, 6)
    return json.loads((out / f"swarm_{scenario}_{case}_metrics.json").read_text())


def test_three_members_fly_the_circle_phase_shifted_apart(tmp_path, capsys):
    m = _fly(tmp_path, capsys, "circle", "--groups", "2")
    assert m["frames"] == FRAMES and m["error"] is None and m["groups"] == 2
    assert m["datagrams_foreign"] == 0                          # a stale bundle only follows a command sent again:
    assert m["datagrams_rejected"] <= m["datagrams_resent"]     # the SITL's answer to it, or the first one, late
    assert max(m["rms_m"]) < 1e-4 and max(m["max_m"]) < 1e-4      # float32 telemetry's resolution, as alone
    chord_m = 2 * 0.8 * math.sin(math.pi / MEMBERS)                 # neighbours 2 pi / 3 apart on r = 0.8 m
    assert m["min_separation_m"] == pytest.approx(chord_m, abs=1e-3)


def test_three_running_members_fly_the_line_abreast_in_the_wind_member_0_as_alone(tmp_path, capsys,
                                                                                   running_fleet):
    host, port = running_fleet.addresses[0]
    first = f"udp:{host}:{port}"
    m = _fly(tmp_path, capsys, "line", "--spacing", "1.5", "--wind", "--connect", first)
    with LockstepClient(f"udp:{host}:{port + 1}") as member_1:   # the shared fleet got its parameters back
        assert member_1.get_param("WIND_ENABLE") == 0.0 and member_1.get_param("INIT_Z") == 0.0
    assert m["frames"] == FRAMES and m["error"] is None
    assert max(m["max_m"]) < 0.01                                    # the observer holds them in the gusts
    assert m["min_separation_m"] == pytest.approx(1.5, abs=0.01)
    assert len(set(m["rms_m"])) == MEMBERS                           # WIND_SEED = seed + i: each its own gusts
    # member 0 flies the paper's line in its frame with seed 0: the single vehicle's flight, bit for bit
    assert main(["line", "--closed-loop", "--wind", "--frames", str(FRAMES), "--connect", first,
                 "--out", str(tmp_path / "alone")]) == 0
    alone = json.loads((tmp_path / "alone" / "line_closed_loop_wind_metrics.json").read_text())
    assert m["max_m"][0] == alone["max_m"]
    assert m["rms_m"][0] == pytest.approx(alone["rms_m"], rel=1e-14)  # the mean's summation order differs


@pytest.mark.parametrize("argv, says", [
    (["circle", "--fleet", "0"], "--fleet"),
    (["square", "--fleet", "3"], "invalid choice"),
    (["circle", "--fleet", "3", "--spacing", "1"], "--spacing is the line's"),
    (["line", "--fleet", "3", "--radius", "2"], "--radius is the circle's"),
    (["circle", "--fleet", "3", "--connect", "udp:127.0.0.1:14560", "--sitl", "separate"], "--sitl"),
    (["circle", "--fleet", "3", "--keep-params"], "--keep-params needs --connect"),
    (["circle", "--fleet", "50", "--instance", "60", "--sitl", "separate"], "beyond 99"),
    (["circle", "--fleet", "50", "--instance", "990"], "beyond 999"),
    (["circle", "--fleet", "1001"], "--fleet"),
    (["line", "--fleet", "3", "--spacing", "-1"], "--spacing"),
    (["circle", "--fleet", "3", "--groups", "4"], "at most one group per member"),
    (["circle", "--fleet", "3", "--groups", "0"], "--groups"),
])
def test_bad_options_are_one_line_and_exit_2(capsys, argv, says):
    with pytest.raises(SystemExit) as e:
        main(["swarm", *argv])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gcs_scripts: error: ") and says in err[0]


def test_a_member_another_client_drives_refuses_the_swarm_with_the_sitls_reason(running_fleet):
    host, port = running_fleet.addresses[2]
    with LockstepClient(f"udp:{host}:{port}") as other:
        other.reset()
        other.step_controls((0.5, 0.5, 0.5, 0.5))                  # the driver of member 2 until a reset
        with SwarmLink([(host, port)], timeout_s=0.5, retries=2) as link:
            link.connect()
            with pytest.raises(Rejected, match=r"rejected: 127\.0\.0\.1:\d+ sysid 255 drives"):
                link.step(np.full((4, 1), 0.5, dtype=np.float32), 10000)
        other.reset()
