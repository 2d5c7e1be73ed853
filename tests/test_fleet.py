"""`python -m sitl --fleet`: members on their instances' endpoints, each its single vehicle bit for
bit, two runs the same bits, autopilot members beside scripted ones at their own rates, fake
autopilots in numbers, the interactive clock's late commands and stragglers, collisions told,
spawn and despawn (Zenoh, the fleet file's times, an autopilot told), and the fleet file's and
options' errors (exit 2, one line). Members bind free ports (`listen`, `autopilot_port`): a test
never takes the instances' own ports, which other SITLs may hold."""
from __future__ import annotations

import json
import math
import random
import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.profiles.ardupilot import packets
from support.fleet import Fleet, Member, table, write
from support.processes import ROOT, port_free

DT_US = 10000
HOME = "47.397742,8.545594,488.0"


def controls(k: int, i: int) -> list[float]:
    return [0.5 + 0.05 * math.sin(k / 7.0 + i + r) for r in range(4)]


def fly(members: list[Member], steps: int) -> list[list[bytes]]:
    """Every member stepped `steps` frames of its own varying controls, in lock-step: the payloads."""
    out = [[] for _ in members]
    for k in range(steps):
        for i, m in enumerate(members):
            m.send(k * DT_US, controls(k, i))
        for i, m in enumerate(members):
            payload, msg = m.state()
            assert msg.time_usec == (k + 1) * DT_US
            out[i].append(payload)
    return out


def parsed(*argv: str):
    """`python -m sitl`'s parser (telemetry and fault options too) and argv parsed by it."""
    from sitl import faults as faults_mod
    from sitl.options import build_parser
    from sitl.telemetry import add_arguments

    parser = build_parser()
    add_arguments(parser)
    faults_mod.add_arguments(parser)
    return parser, parser.parse_args(list(argv))


def server(*argv: str):
    """A fleet served in this process (sitl.fleet.Fleet, no telemetry, no loop running): the test
    spawns, steps and despawns it."""
    from sitl.fleet import Fleet as FleetServer
    from sitl.fleet_file import WorldSpec
    from sitl.telemetry import NullFleetTelemetry

    parser, args = parsed("--no-zenoh", "--no-gcs-stream", *argv)
    return FleetServer(args, WorldSpec(), NullFleetTelemetry(), parser.get_default("profile_options"))


def test_members_are_their_single_vehicles_bit_for_bit_and_two_runs_agree(spawn, tmp_path):
    from sitl.geo import Home
    from wire.fleet import grid_offsets_ne

    offsets = grid_offsets_ne(3)
    path = write(tmp_path, "".join(table(offset_m=list(ne)) for ne in offsets))
    runs = []
    for _ in range(2):
        fleet = Fleet(spawn, path, 3, "--instance", "40", "--param", "WIND_ENABLE=1")
        runs.append(fly([Member(fleet.udp[41 + i]) for i in range(3)], 60))
        fleet.kill()
    assert runs[0] == runs[1], "strict world: the same commands give the same bits"
    origin = Home(*map(float, HOME.split(",")))
    for i, (north, east) in enumerate(offsets):
        lat, lon = origin.projection.reproject(north, east)
        alone = spawn("-m", "sitl", "--no-zenoh", "--no-gcs-stream", "--listen", "udp:127.0.0.1:0",
                      "--home", f"{lat!r},{lon!r},{origin.alt_m!r}", "--param", "WIND_ENABLE=1")
        port = int(alone.line().split("udp:127.0.0.1:")[1].split()[0])
        driver = Member(port)
        single = []
        for step in range(60):
            driver.send(step * DT_US, controls(step, i))
            single.append(driver.state()[0])
        alone.kill()
        assert single == runs[0][i], f"member {i} differs from its vehicle alone"


def test_fleet_n_puts_members_on_their_instances_ports_and_a_grid():
    """--fleet N --instance K: member i as `python -m sitl --instance K+i` (ports, system id, keys),
    its home on the grid (no socket opened here)."""
    from sitl import fleet_file
    from sitl.options import from_namespace
    from wire.fleet import grid_offsets_ne

    parser, args = parsed("--no-zenoh", "--px4", "--fleet", "5", "--instance", "7", "--spacing", "3")
    world, specs = fleet_file.load("5", 7, 3.0)
    opts = [from_namespace(fleet_file.member_namespace(args, world, s, i, parser.get_default("profile_options")), 999)
            for i, s in enumerate(specs)]
    assert [o.port for o in opts] == [14567 + i for i in range(5)]
    assert [o.plan.port for o in opts] == [4567 + i for i in range(5)]
    assert [o.sysid for o in opts] == [8 + i for i in range(5)]
    assert [o.args.vehicle_id for o in opts] == [str(8 + i) for i in range(5)]
    for o, (north, east) in zip(opts, grid_offsets_ne(5, 3.0)):
        x, y = opts[0].home.projection.project(o.home.lat_deg, o.home.lon_deg)
        assert abs(x - north) < 1e-6 and abs(y - east) < 1e-6
    assert grid_offsets_ne(5, 3.0) == [(0.0, 0.0), (0.0, 3.0), (0.0, 6.0), (3.0, 0.0), (3.0, 3.0)]


def test_a_member_with_its_wind_seed_differs_from_the_next(spawn, tmp_path):
    path = write(tmp_path, '[world]\nseed = 7\nparam = { WIND_ENABLE = 1 }\n' + table() + table())
    fleet = Fleet(spawn, path, 2, "--instance", "50")
    members = [Member(fleet.udp[51 + i]) for i in range(2)]
    for step in range(40):
        for m in members:
            m.send(step * DT_US, [0.5] * 4)
        states = [m.state()[1] for m in members]
    fleet.kill()
    assert (states[0].vx, states[0].vy) != (states[1].vx, states[1].vy), "turbulence seeded per member"


def test_an_ardupilot_member_at_its_rate_beside_a_scripted_one(spawn, tmp_path):
    """Mixed rates in one world: ArduPilot's 1200 Hz frames and a udp member's 100 Hz frames on
    one clock: the udp member's frame ending at 10 ms is integrated and answered only once the
    world's time has reached the tick before it (11 ArduPilot frames of 833 us; no interaction:
    it need not wait for the 12th, which ends with it)."""
    fleet = Fleet(spawn, write(tmp_path, table() + table("ardupilot", offset_m=[5.0, 0.0])), 2, "--instance", "60")
    scripted = Member(fleet.udp[61])
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.settimeout(20)
    ap_port = fleet.autopilot[62]
    scripted.send(0, [0.0] * 4)
    scripted.sock.settimeout(0.3)
    with pytest.raises(socket.timeout):
        scripted.state()   # the world waits for the ArduPilot member
    scripted.sock.settimeout(20)
    answers = []
    for frame in range(1, 13):
        ap.sendto(packets.pack(1200, frame, (1000,) * 4, packets.MAGIC_16), ("127.0.0.1", ap_port))
        answers.append(json.loads(ap.recv(65535)))
        if frame < 11:
            scripted.sock.settimeout(0.0)
            with pytest.raises(BlockingIOError):
                scripted.sock.recv(65535)   # not before the world's time reaches 9167 us
            scripted.sock.settimeout(20)
        elif frame == 11:
            payload, msg = scripted.state()
    fleet.kill()
    assert msg.time_usec == DT_US
    assert [round(a["timestamp"] * 1e6) for a in answers] == [round(f / 1200 * 1e6) for f in range(1, 13)]


def test_an_ardupilot_members_ground_station_gets_its_heartbeats(spawn, tmp_path):
    """An ArduPilot member served in the fleet's loop keeps its ground-station link's wall-clock
    duties: a ground station that spoke to it gets its HEARTBEATs."""
    fleet = Fleet(spawn, write(tmp_path, table("ardupilot")), 1, "--instance", "68")
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(5)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    gcs.sendto(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav), ("127.0.0.1", fleet.udp[69]))
    parser, heartbeats = mavlink.MAVLink(None), []
    deadline = time.monotonic() + 10
    while not heartbeats and time.monotonic() < deadline:
        heartbeats = [m for m in parser.parse_buffer(gcs.recv(65535)) or [] if m.get_type() == "HEARTBEAT"]
    fleet.kill()
    assert heartbeats and heartbeats[0].get_srcSystem() == 69


def test_an_ardupilot_repeat_while_its_frame_waits_gets_that_frames_one_answer(spawn, tmp_path):
    """ArduPilot members are served in the fleet's loop: a repeated servo packet that comes while
    its frame waits for the other member is answered once, by that frame's answer, never by the
    previous frame's state and never twice."""
    fleet = Fleet(spawn, write(tmp_path, table("ardupilot") + table("ardupilot", offset_m=[5.0, 0.0])), 2,
                  "--instance", "64")
    socks = []
    for sysid in (65, 66):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(20)
        socks.append((s, ("127.0.0.1", fleet.autopilot[sysid])))
    (a, a_addr), (b, b_addr) = socks
    stamps = []
    for frame in (1, 2):
        a.sendto(packets.pack(1200, frame, (1000,) * 4), a_addr)
        a.sendto(packets.pack(1200, frame, (1000,) * 4), a_addr)   # the repeat, while the world waits for b
        b.sendto(packets.pack(1200, frame, (1000,) * 4), b_addr)
        stamps.append(round(json.loads(a.recv(65535))["timestamp"] * 1e6))
        b.recv(65535)
    fleet.kill()
    assert stamps == [round(1e6 / 1200), round(2e6 / 1200)]


def test_spawn_and_despawn_at_run_time_open_and_close_endpoints():
    """In one process: Fleet.request('spawn') serves a new member on its instance's port at the
    world's time; 'despawn' closes it and tells its ground stations."""
    k = 70
    fleet = server("--fleet", "1")
    free = "udp:127.0.0.1:0"
    try:
        first = fleet.request("spawn", {"instance": k, "listen": free})
        assert first["ok"] and first["vehicle_id"] == str(k + 1), first
        second = fleet.request("spawn", {"instance": k + 1, "offset_m": [0.0, 4.0], "listen": free})
        assert second["ok"] and second["vehicle_id"] == str(k + 2)
        assert not port_free(second["udp_port"], socket.SOCK_DGRAM)
        taken = fleet.request("spawn", {"instance": k + 1, "listen": free})
        assert not taken["ok"] and "instance" in taken["error"]
        bad = fleet.request("spawn", {"instance": k + 2, "colour": "red"})
        assert not bad["ok"] and "colour" in bad["error"]
        listed = fleet.request("members", {})
        assert [m["vehicle_id"] for m in listed["members"]] == [str(k + 1), str(k + 2)]
        gone = fleet.request("despawn", {"vehicle_id": str(k + 2)})
        assert gone["ok"] and port_free(second["udp_port"], socket.SOCK_DGRAM)
        assert not fleet.request("despawn", {"vehicle_id": "nobody"})["ok"]
    finally:
        fleet.close()


@pytest.mark.parametrize("text, needle", [
    ('[[vehicle]]\nprofile = "gazebo"\n', "profile"),
    ('[[vehicle]]\ncolour = 1\n', "colour"),
    ('[[vehicle]]\ninstance = 3\n[[vehicle]]\ninstance = 3\n', "share instance"),
    ('[world]\nclock = "fast"\n[[vehicle]]\n', "clock"),
    ('[world]\n', "no [[vehicle]]"),
    ('[[vehicle]]\noffset_m = [1.0]\n', "offset_m"),
    ('[[vehicle]]\nparam = { NOT_A_PARAM = 1 }\n', "NOT_A_PARAM"),
    ('[[vehicle]\n', "not TOML"),
    ('[[vehicle]]\nspawn_s = 2.0\ndespawn_s = 1.0\n', "despawn_s"),
    ('[[vehicle]]\nspawn_s = 2.0\n', "at the start"),
    ('[world.interactions]\nrestitution = 3.0\n[[vehicle]]\n', "[world.interactions]"),
])
def test_bad_fleet_files_exit_2_with_one_line(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    r = subprocess.run([sys.executable, "-m", "sitl", "--no-zenoh", "--fleet", str(path), "--instance", "700"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stdout == "", r
    assert len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr and r.stderr.startswith("quadsitl: error:"), r.stderr


@pytest.mark.parametrize("argv, needle", [
    (["--fleet", "0"], "--fleet 0"),
    (["--fleet", "2", "--listen", "udp:127.0.0.1:0"], "--listen"),
    (["--fleet", "2", "--sysid", "3"], "--sysid"),
    (["--fleet", "2", "--straggler-s", "1"], "--realtime"),
    (["--spacing", "3"], "--fleet"),
    (["--fleet", "2", "--spacing", "-1"], "--spacing"),
    (["--fleet", "2", "--instance", "999"], "instances beyond"),
])
def test_bad_fleet_options_exit_2_with_one_line(argv, needle):
    r = subprocess.run([sys.executable, "-m", "sitl", "--no-zenoh", *argv], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_px4_members_share_one_clock_and_a_silent_one_holds_the_strict_world(spawn, tmp_path, monkeypatch):
    """Two PX4 members (fake PX4s on their TCP links): their sensors' times advance together; when
    one PX4 goes away, the strict world waits for it and the other's sensors stop too."""
    from support.px4 import FakePx4

    monkeypatch.setenv("PX4_SIM_SPEED_FACTOR", "20")
    fleet = Fleet(spawn, write(tmp_path, table("px4") + table("px4", offset_m=[0.0, 2.0])), 2, "--instance", "80")
    a, b = FakePx4(fleet.autopilot[81]), FakePx4(fleet.autopilot[82])
    for _ in range(20):
        sa, sb = a.next_sensor(5.0), b.next_sensor(5.0)
        assert sa is not None and sb is not None
        assert abs(sa.time_usec - sb.time_usec) <= 4000, (sa.time_usec, sb.time_usec)
    a.close()
    last_b = b.drain(1.0)
    assert b.next_sensor(1.0) is None, "the world waits for the PX4 that left"
    b.close()
    assert last_b is None or last_b.time_usec > 0


def test_interactive_world_takes_late_commands_and_freezes_then_removes_a_silent_driver(spawn, tmp_path):
    fleet = Fleet(spawn, write(tmp_path, table() + table()), 2, "--instance", "90", "--realtime", "1",
                  "--straggler-s", "0.5")
    driver = Member(fleet.udp[91])
    texts, times = driver.texts, []
    for _ in range(5):   # always the first frame's time: late, taken, never rejected
        driver.send(0, [0.5] * 4)
        _, msg = driver.state()
        times.append(msg.time_usec)
    assert times == sorted(times) and times[-1] > 0
    driver.sock.settimeout(5.0)
    while not any("removed" in t for t in texts):
        try:
            data = driver.sock.recv(65535)
        except socket.timeout:
            raise AssertionError(f"no 'removed' within 5 s; STATUSTEXTs: {texts}, times {times}") from None
        for msg in driver.mav.parse_buffer(data) or []:
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
    assert not any("rejected" in t for t in texts), texts
    frozen = [i for i, t in enumerate(texts) if "frozen" in t]
    removed = [i for i, t in enumerate(texts) if "removed" in t]
    assert frozen and removed and frozen[0] < removed[0], texts


def test_a_collision_is_told_to_both_members_ground_stations(spawn, tmp_path):
    path = write(tmp_path, "[world.interactions]\ncollisions = true\n"
                 + table(param="{ INIT_VX = 1.0, INIT_Z = 2.0 }")
                 + table(offset_m=[0.0, 1.0], param="{ INIT_VX = -1.0, INIT_Z = 2.0 }"))
    fleet = Fleet(spawn, path, 2, "--instance", "100")
    members = [Member(fleet.udp[101 + i]) for i in range(2)]
    for step in range(80):
        for m in members:
            m.send(step * DT_US, [0.55] * 4)
        for m in members:
            m.state()
    assert any("collision with 102" in t for t in members[0].texts), members[0].texts
    assert any("collision with 101" in t for t in members[1].texts), members[1].texts


def test_a_fleet_on_zenoh_spawns_and_despawns_over_queries(spawn, tmp_path):
    """Members publish as alone, the fleet's sample holds them all, and members spawn and despawn
    at run time through the fleet's queryables."""
    from support.collector import Collector
    from support.processes import free_tcp_port

    k = 110
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    prefix = f"fleettest{random.randrange(10 ** 6)}"
    fleet = Fleet(spawn, write(tmp_path, table() + table(offset_m=[0.0, 2.0])), 2, "--instance", str(k),
                  "--zenoh-prefix", prefix, f"--zenoh-listen={endpoint}", "--zenoh-priority", "normal", zenoh=True)
    collector = Collector(endpoint, f"{prefix}/**")
    members = [Member(fleet.udp[k + 1 + i]) for i in range(2)]
    step = 0
    while not collector.topic("state") or not any(f"fleet{k}/state" in key for key, _ in collector.samples):
        assert step < 2000, "no state samples"
        for m in members:
            m.send(step * DT_US, [0.5] * 4)
        for m in members:
            m.state()
        step += 1
    ids = {s["vehicle_id"] for key, s in collector.samples if key.endswith("/state") and "/fleet" not in key}
    assert ids <= {str(k + 1), str(k + 2)} and ids
    replies = [json.loads(r.ok.payload.to_string()) for r in
               collector.session.get(f"{prefix}/fleet{k}/spawn", payload=json.dumps({"instance": k + 2, "listen": "udp:127.0.0.1:0"}),
                                     timeout=20)]
    assert replies and replies[0]["ok"] and replies[0]["vehicle_id"] == str(k + 3), replies
    newcomer = Member(replies[0]["udp_port"])
    for m in (*members, newcomer):
        m.send(step * DT_US if m is not newcomer else 0, [0.5] * 4)
    assert newcomer.state()[1].time_usec == DT_US
    for m in members:
        m.state()
    listed = collector.get(f"{prefix}/fleet{k}/members")
    assert [m["vehicle_id"] for m in listed[0]["members"]] == [str(k + 1), str(k + 2), str(k + 3)]
    gone = [json.loads(r.ok.payload.to_string()) for r in
            collector.session.get(f"{prefix}/fleet{k}/despawn", payload=json.dumps({"vehicle_id": str(k + 3)}),
                                  timeout=20)]
    assert gone[0]["ok"], gone
    assert port_free(replies[0]["udp_port"], socket.SOCK_DGRAM)
    collector.session.close()


def test_fake_autopilots_in_numbers_share_one_clock(spawn, tmp_path, monkeypatch):
    """Eight ArduPilot members (1200 Hz, stepped by their servo packets) and four PX4 members
    (4 ms, free-running before PX4's first controls) in one strict world: every ArduPilot member
    answers each frame at the same time, and the PX4 members' sensors never run ahead of the
    world the ArduPilots hold."""
    from support.px4 import FakePx4

    monkeypatch.setenv("PX4_SIM_SPEED_FACTOR", "50")
    tables = "".join(table("ardupilot", offset_m=[0.0, 2.0 * i]) for i in range(8))
    tables += "".join(table("px4", offset_m=[4.0, 2.0 * i]) for i in range(4))
    fleet = Fleet(spawn, write(tmp_path, tables), 12, "--instance", "120")
    aps = []
    for i in range(8):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(20)
        aps.append((s, ("127.0.0.1", fleet.autopilot[121 + i])))
    px4s = [FakePx4(fleet.autopilot[129 + i]) for i in range(4)]
    for frame in range(1, 49):
        for s, addr in aps:
            s.sendto(packets.pack(1200, frame, (1000,) * 4, packets.MAGIC_16), addr)
        stamps = {round(json.loads(s.recv(65535))["timestamp"] * 1e6) for s, _ in aps}
        assert stamps == {round(frame / 1200 * 1e6)}, (frame, stamps)
    world_us = round(48 / 1200 * 1e6)
    for px4 in px4s:
        last = px4.drain(0.5)
        assert last is not None and world_us - 8000 <= last.time_usec <= world_us + 4000, (last.time_usec, world_us)
        px4.close()


def test_a_despawned_px4_member_closes_its_autopilots_connection():
    """Despawn tells the autopilot: the PX4 member's TCP link closes (its thread ends), its ground
    stations get a STATUSTEXT."""
    from support.processes import free_tcp_port
    from support.px4 import FakePx4

    fleet = server("--px4", "--fleet", "1")
    port = free_tcp_port()
    try:
        reply = fleet.request("spawn", {"instance": 3, "listen": "udp:127.0.0.1:0", "autopilot_port": port})
        assert reply["ok"], reply
        deadline = time.monotonic() + 20
        while True:   # its thread binds the port
            try:
                px4 = FakePx4(port)
                break
            except ConnectionRefusedError:
                assert time.monotonic() < deadline, "the PX4 member never listened"
                time.sleep(0.05)
        px4.heartbeat()
        gone = fleet.request("despawn", {"vehicle_id": "4"})
        assert gone["ok"], gone
        assert not fleet.running
        px4.sock.settimeout(10)
        try:
            while px4.sock.recv(65536):   # whatever was sent, then the close
                pass
        except ConnectionResetError:   # closed with our heartbeat unread
            pass
        px4.close()
    finally:
        fleet.close()


def test_the_fleet_file_spawns_and_despawns_members_at_their_world_times(tmp_path):
    """spawn_s / despawn_s of a member table act after the frames that reach them (strict world:
    at the same frame in every run)."""
    from sitl import fleet_file
    from vehicle import Params, hover_voltage_v

    path = write(tmp_path, table(instance=5) + table(instance=6, spawn_s=0.05, despawn_s=0.1))
    _, specs = fleet_file.load(str(path), 0, 2.0)
    fleet = server("--fleet", str(path))
    volts = (hover_voltage_v(Params().airframe),) * 4
    seen = []
    try:
        fleet.plan(specs)
        assert list(fleet.running) == ["6"]
        for _ in range(15):
            for running in list(fleet.running.values()):
                fleet.world.submit(running.core.member, volts, None)
            fleet.world.advance()
            seen.append((fleet.world.now_us, sorted(fleet.running)))
    finally:
        fleet.close()
    assert seen[3] == (40000, ["6"]) and seen[4] == (50000, ["6", "7"])
    assert seen[8] == (90000, ["6", "7"]) and seen[9] == (100000, ["6"])



def test_a_wake_while_the_loop_drains_its_wake_socket_is_never_lost():
    """A member thread's wake-up that comes while the loop reads the wake socket: afterwards the
    next wake-up still reaches the loop (it once left the flag set with no byte to come)."""
    import select as select_mod

    from sitl.fleet import WakeUp

    waker = WakeUp()

    class Waking:
        """The wake socket, with a thread's wake-up in the middle of the loop's first read."""

        def __init__(self, sock):
            self.sock, self.first = sock, True

        def recv(self, n):
            data = self.sock.recv(n)
            if self.first:
                self.first = False
                waker.wake()
            return data

    real = waker.reader
    try:
        waker.wake()
        waker.reader = Waking(real)
        waker.drain()
        waker.reader = real
        waker.wake()
        assert select_mod.select([real], [], [], 1.0)[0], "the wake-up after the drain never came"
    finally:
        waker.close()
