"""The ArduPilot profile against a fake ArduPilot (no ArduPilot needed): `python -m sitl
--ardupilot` on free loopback ports (`--ardupilot-port 0`, `--listen udp:127.0.0.1:0`, never 9002),
held to the JSON backend's contract: answers, frames, lock-step, restarts, bad packets, PWM
mapping, and the ground-station link beside it. The process is started and stopped here."""
from __future__ import annotations

import json
import math
import os
import select
import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl.profiles.ardupilot import packets
from sitl.profiles.ardupilot.link import CROSSING_S
from support.processes import ROOT
from support.profiles import ArduPilotSitl, running

os.environ.setdefault("MAVLINK20", "1")
RATE_HZ = 1200
G = 9.81
HOVER_PWM = 1127   # about the hover command 0.127


class FakeArduPilot:
    """Sends servo packets from its own ephemeral port, as ArduPilot does, and reads the answers."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", port)
        self.frame_count = 0

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def exchange(self, frame_count: int, pwm=(1000,) * 4, rate: int = RATE_HZ, magic: int = packets.MAGIC_16,
                 timeout_s: float = 5.0) -> dict:
        self.send(packets.pack(rate, frame_count, pwm, magic))
        return self.answer(timeout_s)

    def answer(self, timeout_s: float = 5.0):
        """The next answer as a dict, checked for ArduPilot's framing; None after timeout_s."""
        if not select.select([self.sock], [], [], timeout_s)[0]:
            return None
        text = self.sock.recv(65535).decode("ascii")
        assert text.startswith("\n{") and text.endswith("}\n") and " " not in text, text
        return json.loads(text)

    def run(self, n: int, pwm=(1000,) * 4, **kw) -> list[dict]:
        """n steps from the next frame_count on."""
        out = []
        for _ in range(n):
            self.frame_count += 1
            out.append(self.exchange(self.frame_count, pwm, **kw))
        return out

    def start(self, pwm=(1000,) * 4, **kw) -> dict:
        self.frame_count = 0
        return self.exchange(0, pwm, **kw)

    def close(self) -> None:
        self.sock.close()


class Gcs:
    """A ground station on the SITL's own UDP link."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink2.MAVLink(None)

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def collect(self, wanted, timeout_s: float = 3.0) -> list:
        """Messages received until one of type `wanted` has come (or timeout_s)."""
        out, end = [], time.monotonic() + timeout_s
        while time.monotonic() < end:
            if select.select([self.sock], [], [], 0.05)[0]:
                out += self.parser.parse_buffer(self.sock.recv(65535)) or []
                if any(m.get_type() == wanted for m in out):
                    break
        return out

    def drops(self) -> dict[str, int]:
        self.send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_USER_2, 0, 0, 0, 0, 0, 0, 0, 0))
        end, out = time.monotonic() + 3.0, {}
        while time.monotonic() < end and not out:
            time.sleep(0.2)
            texts = [m.text for m in self.collect("STATUSTEXT", 0.5) if m.get_type() == "STATUSTEXT"]
            out = {t.split()[1]: int(t.split()[2]) for t in texts if t.startswith("DROP ")}
        return out

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def sitl(tmp_path):
    with running(ArduPilotSitl, tmp_path) as s:
        yield s


@pytest.fixture
def ap(sitl):
    fake = FakeArduPilot(sitl.json_port)
    yield fake
    fake.close()


def test_at_rest_on_the_ground_at_home_one_step_per_new_frame_count(ap):
    first = ap.start()
    msgs = [first] + ap.run(1199)
    assert [m["timestamp"] for m in msgs] == pytest.approx([(k + 1) / RATE_HZ for k in range(1200)], abs=1e-12)
    for m in (msgs[0], msgs[-1]):
        assert m["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -G], abs=1e-6)
        assert m["imu"]["gyro"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
        assert m["quaternion"] == pytest.approx([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])   # heading 90 deg
        assert m["velocity"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
        assert m["position"] == pytest.approx([0.0, 0.0, 0.00046], abs=1e-5)   # sunk m g / k into the ground


def test_repeat_is_answered_again_without_a_step_and_a_jump_steps_once(ap, sitl):
    ap.start()
    a = ap.run(10, (HOVER_PWM,) * 4)[-1]
    time.sleep(CROSSING_S)   # ArduPilot re-sends a packet a second after an answer it lost
    again = ap.exchange(ap.frame_count, (2000,) * 4)       # a re-sent packet: its PWM is not applied
    assert again == a
    ap.frame_count += 50
    jumped = ap.exchange(ap.frame_count, (HOVER_PWM,) * 4)
    assert jumped["timestamp"] == pytest.approx(a["timestamp"] + 1 / RATE_HZ)
    assert ap.run(1, (HOVER_PWM,) * 4)[0]["timestamp"] == pytest.approx(a["timestamp"] + 2 / RATE_HZ)
    stale = ap.exchange(ap.frame_count - 20, timeout_s=0.3)
    assert stale is None
    assert ap.run(1)[0]["timestamp"] == pytest.approx(a["timestamp"] + 3 / RATE_HZ)
    deadline = time.monotonic() + 3
    while "jumped" not in sitl.log() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "frame_count jumped from 10 to 60 (49 skipped)" in sitl.log()


def test_restart_by_a_new_source_and_by_frame_count_zero_after_silence(ap, sitl):
    ap.start()
    ap.run(600, (1300,) * 4)                          # off the ground
    assert ap.run(1, (1300,) * 4)[0]["position"][2] < -0.01
    other = FakeArduPilot(sitl.json_port)             # ArduPilot restarted: a new ephemeral port
    try:
        assert other.exchange(0, timeout_s=0.3) is None   # refused while the first one is alive
        time.sleep(1.1)
        m = other.start()
        assert m["timestamp"] == pytest.approx(1 / RATE_HZ)
        assert m["position"] == pytest.approx([0.0, 0.0, 0.00046], abs=1e-5)
        other.run(300, (1300,) * 4)
        assert other.exchange(0, timeout_s=0.3) is None   # frame_count 0 at once: stale, ignored
        time.sleep(1.1)
        m = other.exchange(0)                             # after silence: a restart
        assert m["timestamp"] == pytest.approx(1 / RATE_HZ) and m["velocity"] == pytest.approx([0, 0, 0], abs=1e-9)
    finally:
        other.close()
    log = sitl.log()
    assert "new source" in log and "frame_count 0 after" in log


def test_bad_packets_are_counted_never_answered_and_time_does_not_move(ap, sitl):
    ap.start()
    t = ap.run(5)[-1]["timestamp"]
    good = packets.pack(RATE_HZ, ap.frame_count + 1, [1000] * 16)
    for bad in (b"", b"\x1aH", good[:39], good + b"\0", b"\x00\x00" + good[2:], b"\n{}\n",
                packets.pack(0, ap.frame_count + 1, [1000] * 16), packets.pack(60000, ap.frame_count + 1, [1000] * 16)):
        ap.send(bad)
    assert ap.answer(0.3) is None
    assert ap.run(1)[0]["timestamp"] == pytest.approx(t + 1 / RATE_HZ)
    gcs = Gcs(sitl.udp_port)
    try:
        drops = gcs.drops()
    finally:
        gcs.close()
    assert drops == {"ardupilot_short": 4, "ardupilot_bad_length": 1, "ardupilot_bad_magic": 1,
                     "ardupilot_bad_frame_rate": 2}
    assert sitl.proc.poll() is None


def test_32_channel_packets_and_the_frame_rate_sets_the_step(ap):
    m = ap.start(rate=400, magic=packets.MAGIC_32)
    ms = ap.run(399, rate=400, magic=packets.MAGIC_32)
    assert m["timestamp"] == pytest.approx(1 / 400) and ms[-1]["timestamp"] == pytest.approx(1.0)
    assert ms[-1]["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -G], abs=1e-6)


def _rates_after(ap, pwm, n=60):
    ap.start()
    ap.run(200, (1300,) * 4)    # lift off the ground first
    return ap.run(n, pwm)[-1]["imu"]["gyro"]


@pytest.mark.parametrize("frame_args,pwm,axis,sign", [
    # X: M1 front-right CCW, M2 back-left CCW, M3 front-left CW, M4 back-right CW
    ((), (1350, 1300, 1300, 1350), 0, -1),     # right side up: roll left (FRD p < 0)
    ((), (1350, 1300, 1350, 1300), 1, +1),     # front up: pitch up (q > 0)
    ((), (1350, 1350, 1300, 1300), 2, +1),     # CCW rotors faster: body turns clockwise from above (r > 0)
    # plus (PLUSREV): M1 right CW, M2 left CW, M3 front CCW, M4 back CCW
    (("--ardupilot-frame", "plus"), (1350, 1300, 1325, 1325), 0, -1),
    (("--ardupilot-frame", "plus"), (1325, 1325, 1350, 1300), 1, +1),
    (("--ardupilot-frame", "plus"), (1300, 1300, 1350, 1350), 2, +1),
])
def test_pwm_drives_the_motors_in_ardupilots_order(tmp_path, frame_args, pwm, axis, sign):
    with running(ArduPilotSitl, tmp_path, *frame_args) as sitl:
        ap = FakeArduPilot(sitl.json_port)
        try:
            gyro = _rates_after(ap, pwm)
        finally:
            ap.close()
    assert gyro[axis] * sign > 1e-3
    assert all(abs(g) < abs(gyro[axis]) * 0.01 for i, g in enumerate(gyro) if i != axis)


def test_ground_station_link_shows_the_truth_and_refuses_to_drive(ap, sitl):
    ap.start()
    t = ap.run(119, (1000,) * 4)[-1]["timestamp"]
    gcs = Gcs(sitl.udp_port)
    try:
        gcs.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        state = [m for m in gcs.collect("HIL_STATE_QUATERNION") if m.get_type() == "HIL_STATE_QUATERNION"][0]
        assert state.time_usec == round(t * 1e6) and state.alt == pytest.approx(488000, abs=1)
        gcs.send(mavlink2.MAVLink_hil_actuator_controls_message(state.time_usec, [0.5] * 16, 0, 0))
        texts = [m.text for m in gcs.collect("STATUSTEXT") if m.get_type() == "STATUSTEXT"]
        assert "rejected: ArduPilot drives this vehicle" in texts
        gcs.send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0))
        acks = [m for m in gcs.collect("COMMAND_ACK") if m.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].result == mavlink2.MAV_RESULT_DENIED
    finally:
        gcs.close()
    assert ap.run(1)[0]["timestamp"] == pytest.approx(t + 1 / RATE_HZ)


def test_a_taken_port_is_one_line_and_exit_2():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "sitl", "--ardupilot", "--ardupilot-port", str(port),
                              "--listen", "udp:127.0.0.1:0", "--no-zenoh"], cwd=ROOT, capture_output=True,
                             text=True, timeout=30)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        f"quadsitl: error: --ardupilot udp:127.0.0.1:{port}: cannot bind: Address already in use "
        "(another SITL? give this one its own --instance N)"]


def test_an_instance_arducopter_cannot_reach_is_one_line_and_exit_2():
    """ArduPilot's -I is one byte (-I 300 is instance 44): a fleet member beyond 255 would serve a
    port no ArduCopter connects to, so it is refused before any socket opens."""
    out = subprocess.run([sys.executable, "-m", "sitl", "--ardupilot", "--fleet", "1", "--instance", "256",
                          "--no-zenoh"], cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1] == (
        "quadsitl: error: --ardupilot on instance 256: ArduPilot's -I takes 0..255 (it wraps larger ones onto "
        "other instances' ports); give this vehicle --ardupilot-port")
