"""The ArduPilot profile's pure parts: servo packets, the lock-step rule, the PWM mapping, the
JSON answer, the vehicle, the options and the shipped .parm file (no process, no ArduPilot)."""
from __future__ import annotations

import json
import math
import random
import struct

import pytest

from sitl.options import OptionError, build_parser, parse
from sitl.profiles import ardupilot
from sitl.profiles.common.autopilot_vehicle import hover_command, motor_time_constant_s
from sitl.profiles.ardupilot import answer, packets, tuning
from sitl.profiles.ardupilot.lockstep import FrameRule, Verdict
from sitl.profiles.ardupilot.motors import PWM_INDEX, controls_from_pwm
from sitl.profiles.ardupilot.params_file import PARM_FILE, parm_text, parse_parm
from sitl.profiles.ardupilot.profile import ardupilot_vehicle
from support.sitl import SocketStub
from vehicle import Params, Simulation

A = Params().airframe


@pytest.mark.parametrize("magic,channels,size", [(packets.MAGIC_16, 16, 40), (packets.MAGIC_32, 32, 72)])
def test_servo_packets_of_16_and_32_channels(magic, channels, size):
    data = packets.pack(1200, 7, range(1000, 1000 + channels), magic)
    assert len(data) == size
    assert packets.parse(data) == (1200, 7, tuple(range(1000, 1000 + channels)))


@pytest.mark.parametrize("data,reason", [
    (b"", "short"), (b"\x1aH\xb0\x04", "short"),
    (packets.pack(1200, 1, [1000] * 16)[:39], "short"),
    (packets.pack(1200, 1, [1000] * 32, packets.MAGIC_32)[:40], "short"),
    (packets.pack(1200, 1, [1000] * 16) + b"\0\0", "bad_length"),
    (b"\x00\x00" + packets.pack(1200, 1, [1000] * 16)[2:], "bad_magic"),
    (b"{json}" * 10, "bad_magic"),
])
def test_bad_packets_are_refused_with_their_reason(data, reason):
    with pytest.raises(packets.BadPacket) as e:
        packets.parse(data)
    assert e.value.reason == reason


def test_lockstep_rule_steps_repeats_jumps_and_restarts():
    rule, a, b = FrameRule(silence_s=1.0), ("127.0.0.1", 5000), ("127.0.0.1", 5001)
    assert rule.judge(a, 0, 0.0).verdict is Verdict.START
    assert rule.judge(a, 1, 0.1).verdict is Verdict.STEP
    assert rule.judge(a, 1, 0.2).verdict is Verdict.REPEAT
    jump = rule.judge(a, 5, 0.3)
    assert jump.verdict is Verdict.JUMP and jump.skipped == 3
    assert rule.judge(a, 3, 0.4).verdict is Verdict.STALE          # a late packet changes nothing
    assert rule.judge(a, 6, 0.5).verdict is Verdict.STEP
    assert rule.judge(a, 0, 1.0).verdict is Verdict.STALE          # back to 0 without silence
    restart = rule.judge(a, 0, 1.6)
    assert restart.verdict is Verdict.RESTART and "frame_count 0" in restart.reason
    assert rule.judge(a, 1, 1.7).verdict is Verdict.STEP
    assert rule.judge(b, 0, 1.8).verdict is Verdict.REFUSED        # a second source while a is alive
    assert rule.judge(a, 2, 1.9).verdict is Verdict.STEP           # ... changed nothing
    new = rule.judge(b, 0, 2.9)
    assert new.verdict is Verdict.RESTART and "new source" in new.reason
    assert rule.judge(a, 3, 4.0).verdict is Verdict.RESTART        # the old source again is a new one


def test_lockstep_rule_wraps_frame_count():
    rule = FrameRule()
    rule.judge("s", 2 ** 32 - 1, 0.0)
    assert rule.judge("s", 0, 0.0).verdict is Verdict.STEP


def test_pwm_mapping_of_both_frames():
    assert controls_from_pwm([1000, 1500, 2000, 1250], PWM_INDEX["x"]) == (0.0, 0.5, 1.0, 0.25)
    assert controls_from_pwm([0, 2500, 1100, 1900], PWM_INDEX["x"]) == (0.0, 1.0, pytest.approx(0.1), pytest.approx(0.9))
    # plus (PLUSREV): M1 right, M2 left, M3 front, M4 back drive our rotors front, right, rear, left
    assert controls_from_pwm([1100, 1200, 1300, 1400], PWM_INDEX["plus"]) == pytest.approx((0.3, 0.1, 0.4, 0.2))


def test_answer_is_strict_json_with_the_frames_of_the_contract():
    p = ardupilot_vehicle(Params(), "x", 1200)
    sim = Simulation(p)
    sim.step((p.airframe.vmin_v,) * 4)
    text = answer.encode(answer.state_values(sim)).decode("ascii")
    assert text.startswith("\n{") and text.endswith("}\n") and " " not in text
    assert list(json.loads(text)) == ["timestamp", "imu", "position", "velocity", "quaternion"]
    msg = json.loads(text)
    assert msg["timestamp"] == pytest.approx(1 / 1200)
    assert msg["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -9.81], abs=1e-6)
    assert msg["imu"]["gyro"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    h = math.sqrt(0.5)   # INIT_YAW 0 is east in ENU: heading 90 deg, NED <- FRD
    assert msg["quaternion"] == pytest.approx([h, 0.0, 0.0, h])
    assert msg["position"] == pytest.approx([0.0, 0.0, A.mass_kg * A.gravity_mps2 / p.ground.stiffness_npm], abs=1e-7)


def _float32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def test_answer_reads_back_as_ardupilot_stores_each_number():
    """Doubles (timestamp, position) read back exactly; floats (gyro, accel_body, velocity,
    quaternion) as the float32 nearest the value, what strtof gives for the value's own text, also
    for values next to a midpoint between two float32s (where rounding their 9 digits would err)."""
    rng = random.Random(7)
    for trial in range(2000):
        values = [rng.uniform(-1, 1) * 10.0 ** rng.randint(-8, 4) for _ in range(17)]
        if trial % 2:   # just above a float32 midpoint: 9 digits of the double itself round down
            values = [math.nextafter((_float32(v) + math.nextafter(_float32(v), math.inf)) / 2, math.inf)
                      for v in values]
        msg = json.loads(answer.encode(tuple(values)))
        read = [msg["timestamp"], *msg["imu"]["gyro"], *msg["imu"]["accel_body"], *msg["position"],
                *msg["velocity"], *msg["quaternion"]]
        doubles = {0, 7, 8, 9}
        assert [r if i in doubles else _float32(r) for i, r in enumerate(read)] == \
               [v if i in doubles else _float32(v) for i, v in enumerate(values)]


def test_profile_vehicle_from_the_frame_rate():
    for rate, substeps in ((1200, 1), (400, 1), (100, 1), (50, 2)):
        p = ardupilot_vehicle(Params(), "plus", rate)
        assert p.integration.dt_s == pytest.approx(1 / rate) and p.integration.substeps == substeps
        assert p.integration.h_s <= 0.01 and p.ground.enabled and p.airframe.frame == "plus"
    assert ardupilot_vehicle(Params().replace("initial", pos_enu_m=(1.0, 2.0, 3.0)), "x", 1200).initial.pos_enu_m == (1.0, 2.0, 3.0)


def test_options_default_ports_and_checks(tmp_path):
    opts = parse(build_parser(), ["--ardupilot", "--instance", "3"])
    assert opts.profile is ardupilot and opts.plan.port == 9032 and opts.port == 14563 and opts.plan.frame == "x"
    for args, needle in ((["--ardupilot-port", "70000"], "--ardupilot-port"),
                         (["--ardupilot-host", "example.com"], "--ardupilot-host"),
                         (["--ardupilot-frame", "h"], "--ardupilot-frame"),
                         (["--param", "SIM_MASS=-1"], "SIM_MASS")):
        tlog = tmp_path / "x.tlog"
        with pytest.raises(OptionError) as e:
            parse(build_parser(), ["--ardupilot", "--tlog", str(tlog), *args])
        assert needle in str(e.value) and not tlog.exists()


def test_shipped_parm_is_the_derivation():
    assert PARM_FILE.read_text() == parm_text(Params())
    values = parse_parm(PARM_FILE.read_text())
    assert values["FRAME_CLASS"] == 1 and values["FRAME_TYPE"] == 1 and values["MOT_THST_EXPO"] == 0
    assert values["MOT_SPIN_MAX"] == pytest.approx(0.5589, abs=1e-4)
    assert values["MOT_SPIN_ARM"] < values["MOT_SPIN_MIN"] < hover_command(A) < values["MOT_SPIN_MAX"]
    # ArduPilot's thrust t maps to the command SPIN_MIN + (SPIN_MAX - SPIN_MIN) t: t_hover gives c = 0.127
    c = values["MOT_SPIN_MIN"] + (values["MOT_SPIN_MAX"] - values["MOT_SPIN_MIN"]) * values["MOT_THST_HOVER"]
    assert c == pytest.approx(0.12737, abs=1e-5)
    assert parse_parm(parm_text(Params(), "plus"))["FRAME_TYPE"] == 6


def test_rate_loops_have_the_chosen_damping():
    tau = motor_time_constant_s(A)
    values = tuning.ardupilot_params(Params())
    k_roll, _, k_yaw = tuning.angular_accel_per_command(A, "x")
    assert k_roll == pytest.approx(315, rel=0.01) and k_yaw == pytest.approx(41.8, rel=0.01)
    kp, kd = values["ATC_RAT_RLL_P"], values["ATC_RAT_RLL_D"]
    wn = math.sqrt(k_roll * kp / tau)
    assert (1 + k_roll * kd) / (2 * tau * wn) == pytest.approx(0.7)
    assert 1 / (2 * math.sqrt(k_yaw * values["ATC_RAT_YAW_P"] * tau)) == pytest.approx(0.7)
    assert 1 / (2 * math.sqrt(k_yaw * 0.3 * tau)) < 0.4   # copter.parm's stock yaw P: underdamped


def test_a_repeat_that_crossed_its_answer_is_not_answered_twice():
    """ArduPilot re-sends a packet only after a second without an answer: a repeat that comes
    while its frame waits, or just after its answer went, was on its way before the answer and
    gets none (a second answer would be read as the next frame's); a later one (the answer was
    lost) gets the same answer again, without a step."""
    from sitl.core import VehicleCore
    from sitl.geo import Home
    from sitl.profiles.ardupilot.link import CROSSING_S, ArduPilotLink
    from sitl.telemetry import NullTelemetry

    now = [10.0]
    sock = SocketStub()
    link = ArduPilotLink(VehicleCore(Params(), Home(), 1, NullTelemetry()), sock, "x", clock=lambda: now[0])
    source, packet = ("127.0.0.1", 5000), packets.pack(1200, 1, (1000,) * 4)
    link.on_datagram(packet, source)
    assert [json.loads(m)["timestamp"] for m in sock.sent] == [pytest.approx(1 / 1200)]
    now[0] += CROSSING_S / 2
    link.on_datagram(packet, source)
    assert len(sock.sent) == 1, "crossed the answer: not answered again"
    now[0] += CROSSING_S
    link.on_datagram(packet, source)
    assert len(sock.sent) == 2 and sock.sent[1] == sock.sent[0], "the answer was lost: the same one again"
    assert link.stats["repeats"] == 2 and link.stats["crossed_repeats"] == 1 and link.core.sim.k == 1
