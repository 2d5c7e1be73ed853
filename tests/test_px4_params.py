"""The shipped PX4 parameter file: it is what the derivation gives, and the derivation agrees with
the vehicle's own model."""
import math
import struct

import pytest

from sitl.profiles.px4 import tuning
from sitl.profiles.px4.load_params import env_lines, wire_value
from sitl.profiles.px4.params_file import PARAMS_FILE, params_text
from sitl.profiles.px4.qgc_params import parse_params
from vehicle import Params, Simulation, hover_rotor_speed_radps

A = Params().airframe


def test_shipped_file_matches_the_derivation():
    assert PARAMS_FILE.read_text() == params_text(Params())


def test_thrust_settings():
    values = tuning.px4_params(Params())
    assert values["MPC_THR_HOVER"] == pytest.approx(0.1274, abs=1e-4)
    assert tuning.saturation_command(A) == pytest.approx(0.5589, abs=1e-4)
    assert 0.05 <= values["MPC_THR_MIN"] < values["MPC_THR_HOVER"] < values["MPC_THR_MAX"] < tuning.saturation_command(A)
    assert tuning.motor_time_constant_s(A) == pytest.approx(0.161, abs=1e-3)


def test_hover_command_holds_the_weight_at_steady_state():
    p = Params().replace("airframe", frame="x").replace("initial", pos_enu_m=(0.0, 0.0, 5.0),
                                                        rotor_radps=(hover_rotor_speed_radps(A),) * 4)
    sim = Simulation(p.replace("ground", enabled=False))
    volts = A.vmin_v + tuning.hover_command(A) * (A.vmax_v - A.vmin_v)
    for _ in range(200):
        sim.step((volts,) * 4)
    assert sim.vel_enu_mps[2] == pytest.approx(0.0, abs=1e-6)
    assert sim.rotor_inputs()[0] == pytest.approx(A.mass_kg * A.gravity_mps2, rel=1e-6)


def test_rotor_geometry_is_px4_quad_x():
    geo = tuning.rotor_geometry(A)
    a = A.arm_length_m / math.sqrt(2)
    km = A.drag_coeff_d / A.thrust_coeff_b
    # 0 front-right CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW (FRD: y right)
    expected = [(a, a, km), (-a, -a, km), (a, -a, -km), (-a, a, -km)]
    for got, want in zip(geo, expected, strict=True):
        assert got == pytest.approx(want)


def test_allocation_is_px4s_normalised_x_mixer():
    mix = tuning.px4_allocation(A)
    s = math.sqrt(0.5)
    assert mix[:, 0] == pytest.approx([-s, s, s, -s])   # roll right: left rotors up
    assert mix[:, 1] == pytest.approx([s, -s, s, -s])   # pitch up: front rotors up
    assert mix[:, 2] == pytest.approx([1, 1, -1, -1])   # yaw right (NED +z): CCW rotors up
    assert mix[:, 5] == pytest.approx([-1, -1, -1, -1])


def test_yaw_gains_give_the_design_damping():
    values = tuning.px4_params(Params())
    k = tuning.angular_accel_per_command(A)[2]
    tau = tuning.motor_time_constant_s(A)
    damping = 1 / (2 * math.sqrt(k * values["MC_YAWRATE_P"] * tau))
    assert damping == pytest.approx(tuning.RATE_LOOP_DAMPING)
    assert 1 / (2 * math.sqrt(k * 0.2 * tau)) < 0.3  # PX4's default yaw rate P would ring
    assert values["MC_YAW_P"] < 1 / (2 * damping * tau)


def test_qgc_round_trip_env_lines_and_int32_bytewise():
    text = params_text(Params())
    values = parse_params(text)
    assert values["CA_ROTOR_COUNT"] == 4 and isinstance(values["CA_ROTOR_COUNT"], int)
    assert values["MPC_THR_HOVER"] == pytest.approx(tuning.hover_command(A), rel=1e-6)
    assert "export PX4_PARAM_CA_ROTOR_COUNT=4" in env_lines(values)
    field, kind = wire_value(4)
    assert kind == 6 and struct.unpack("<i", struct.pack("<f", field))[0] == 4
    with pytest.raises(ValueError, match="line 1"):
        parse_params("1\t1\tX\n")


def test_flight_check_judges_a_recorded_flight():
    from types import SimpleNamespace

    from sitl.profiles.px4.flight_check import Track, judge, passed

    track = Track()
    for i in range(600):  # 30 s at 20 Hz: on the ground, climb to 2.6 m, hold at 2.45 m 0.2 m east
        t = i * 0.05
        alt = 0.0 if t < 2 else min(2.6, (t - 2) * 1.0) if t < 6 else 2.45
        east = 0.2 if t >= 6 else 0.0
        track.add(SimpleNamespace(get_type=lambda: "LOCAL_POSITION_NED", time_boot_ms=t * 1e3, x=0.0, y=east, z=-alt))
        track.add(SimpleNamespace(get_type=lambda: "ATTITUDE", time_boot_ms=t * 1e3, yaw=math.radians(179 if t < 3 else -178)))
    figures = judge(track, takeoff_s=2.0, hold_start_s=8.0, land_s=29.0)
    assert figures["max_alt_m"] == pytest.approx(2.6)
    assert figures["hold_alt_err_m"] == pytest.approx(0.05)
    assert figures["hold_pos_err_m"] == pytest.approx(0.2)
    assert figures["heading_change_deg"] == pytest.approx(3.0)  # across the +-180 deg wrap
    assert passed(figures)
    assert not passed(dict(figures, max_alt_m=2.9))
