"""Wind as air velocity and drag against closed forms (docs/model.md sections 13 and 14)."""
import math

import numpy as np
import pytest

from vehicle import Params, Simulation, hover_rotor_speed_radps
from vehicle.model import make_derivative

RHO = 1.225


def _free(p: Params) -> Params:
    return p.replace("ground", enabled=False)


def test_terminal_velocity_of_a_level_free_fall_is_the_closed_form():
    cda = 0.05
    p = _free(Params()).replace("drag", cda_z_m2=cda).replace("initial", pos_enu_m=(0.0, 0.0, 1000.0))
    m, g = p.airframe.mass_kg, p.airframe.gravity_mps2
    v_t = math.sqrt(2.0 * m * g / (RHO * cda))                    # 12.24 m/s
    sim = Simulation(p)
    worst = 0.0
    for k in range(1, 2001):
        sim.step((0.0,) * 4)
        worst = max(worst, abs(sim.vel_enu_mps[2] + v_t * math.tanh(g * k * 0.01 / v_t)))
    assert worst < 1e-7                                            # v(t) = -v_t tanh(g t / v_t)
    assert sim.vel_enu_mps[2] == pytest.approx(-v_t, rel=1e-9)


def _wind_params(cda: float, speed: float, rotor_coeff: float = 0.0, attitude: str = "quaternion") -> Params:
    return (_free(Params()).replace("air", model="air", speed_mps=speed, dir_deg=270.0)  # from the west: +x
            .replace("drag", cda_x_m2=cda, cda_y_m2=cda, cda_z_m2=cda, rotor_coeff=rotor_coeff)
            .replace("integration", attitude=attitude))


def _hold_state(p: Params, pitch: float, thrust_n: float):
    """At rest at 10 m, pitched, rotors at the speed giving thrust_n; and the voltage holding it."""
    a = p.airframe
    w = math.sqrt(thrust_n / (4 * a.thrust_coeff_b))
    q = p.replace("initial", pos_enu_m=(0.0, 0.0, 10.0), euler_rad=(0.0, pitch, 0.0), rotor_radps=(w,) * 4)
    return q, a.motor_am2_per_rad * w * w / a.motor_bm_radps2_per_v


def test_steady_tilt_in_a_steady_wind_is_atan_drag_over_weight():
    speed, cda = 5.0, 0.03
    p = _wind_params(cda, speed)
    weight = p.airframe.mass_kg * p.airframe.gravity_mps2
    drag = 0.5 * RHO * cda * speed ** 2
    expected = -math.atan(drag / weight)                   # nose up into the wind blowing towards +x

    def ax(pitch):
        q, volts = _hold_state(p, pitch, weight / math.cos(pitch))
        sim = Simulation(q)
        f = make_derivative(q)
        drive = tuple(q.airframe.motor_bm_radps2_per_v * volts for _ in range(4))
        return f(sim.state, drive, (speed, 0.0, 0.0))[3]

    lo, hi = -0.5, 0.0                                     # ax(lo) < 0 < ax(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ax(mid) < 0 else (lo, mid)
    assert abs(lo - expected) < 0.01 * abs(expected)
    assert lo == pytest.approx(expected, rel=1e-9)
    q, volts = _hold_state(p, expected, math.hypot(weight, drag))
    sim = Simulation(q)
    for _ in range(500):
        sim.step((volts,) * 4)
    assert max(map(abs, np.subtract(sim.pos_enu_m, (0.0, 0.0, 10.0)))) < 1e-6  # it holds there


def test_rotor_drag_is_linear_in_the_in_plane_air_and_the_rotor_speed_sum():
    kr, speed = 2e-5, 4.0
    p = _wind_params(0.0, speed, rotor_coeff=kr)
    wh = hover_rotor_speed_radps(p.airframe)
    q = p.replace("initial", pos_enu_m=(0.0, 0.0, 10.0), rotor_radps=(wh,) * 4)
    sim = Simulation(q)
    d = make_derivative(q)(sim.state, (0.0,) * 4, (speed, 0.0, 3.0))   # the vertical air is out of plane
    assert d[3] == pytest.approx(kr * 4 * wh * speed / q.airframe.mass_kg, rel=1e-12)
    assert d[4] == 0.0


def test_a_vehicle_released_in_a_wind_is_carried_along_as_the_closed_form_says():
    speed, cda = 3.0, 0.05
    p = _wind_params(cda, speed).replace("initial", pos_enu_m=(0.0, 0.0, 10.0))
    p = p.replace("airframe", gravity_mps2=1e-6)          # nearly weightless: only the horizontal drift
    k = 0.5 * RHO * cda / p.airframe.mass_kg
    sim = Simulation(p)
    for _ in range(3000):
        sim.step((0.0,) * 4)
    relative = speed / (1.0 + k * speed * 30.0)           # du_rel/dt = -k u_rel^2
    assert speed - sim.vel_enu_mps[0] == pytest.approx(relative, rel=1e-3) and abs(sim.vel_enu_mps[1]) < 1e-12


def test_wind_direction_is_where_it_comes_from_clockwise_from_north():
    from vehicle.frames import wind_from_bearing_to_enu
    assert np.allclose(wind_from_bearing_to_enu(2.0, 0.0), (0.0, -2.0, 0.0))     # from the north
    assert np.allclose(wind_from_bearing_to_enu(2.0, 90.0), (-2.0, 0.0, 0.0))    # from the east
    assert np.allclose(wind_from_bearing_to_enu(2.0, 270.0), (2.0, 0.0, 0.0))    # from the west


def test_power_and_log_profiles():
    from vehicle.air import profile_factor
    p = Params().air
    assert profile_factor(p.__class__(profile="power", ref_alt_m=10.0, power_exp=0.143), 20.0) == \
        pytest.approx(2.0 ** 0.143)
    log = p.__class__(profile="log", ref_alt_m=10.0, roughness_m=0.03)
    assert profile_factor(log, 10.0) == pytest.approx(1.0)
    assert profile_factor(log, 1.0) == pytest.approx(math.log(1 / 0.03) / math.log(10 / 0.03))
    assert profile_factor(log, 0.01) == 0.0


@pytest.mark.parametrize("profile", ["power", "log"])
def test_a_batch_evaluates_the_profile_as_each_member_does_bit_for_bit(profile):
    from vehicle.air import AirField
    p = Params().air.__class__(model="air", speed_mps=5.0, dir_deg=250.0, profile=profile)
    z = np.r_[-1.0, 0.0, 0.01, 1.0, 10.0, np.random.default_rng(2).uniform(0.0, 300.0, 2000)]
    batch = AirField(p, 0.01, [np.random.default_rng(0)] * len(z)).mean_enu(z)
    single = AirField(p, 0.01, np.random.default_rng(0))
    assert [tuple(float(c[i]) for c in batch) for i in range(len(z))] == [single.mean_enu(float(x)) for x in z]


def test_1_cosine_gust_shape():
    from vehicle.air import gust_shape
    a = Params().air.__class__(gust_enabled=True, gust_t0_s=1.0, gust_rise_s=2.0, gust_hold_s=1.0)
    assert [gust_shape(a, t) for t in (0.5, 1.0, 2.0, 3.0, 3.5, 4.0, 5.0, 6.0)] == \
        pytest.approx([0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 0.5, 0.0])


def test_zenoh_wind_sample_reports_the_air_and_its_drag():
    """Under the air model the wind sample carries the air's velocity and the drag it gives: the
    force the derivative adds to the thrust (physics: m dv/dt - R e3 U1 + m g e3)."""
    from sitl.zenoh_samples import wind_sample
    from vehicle import frames
    from vehicle.model import make_derivative
    p = (Params().replace("ground", enabled=False)
         .replace("air", model="air", speed_mps=6.0, dir_deg=250.0, turb_sigma_mps=0.7)
         .replace("drag", cda_x_m2=0.02, cda_y_m2=0.03, cda_z_m2=0.05, rotor_coeff=1e-5)
         .replace("initial", pos_enu_m=(0.0, 0.0, 5.0), rotor_radps=(hover_rotor_speed_radps(Params().airframe),) * 4))
    sim = Simulation(p)
    for _ in range(50):
        sim.step((2.2, 2.15, 2.2, 2.15))
    sample = wind_sample(sim, "1")
    assert sample["wind_model"] == "air" and sample["random_enu_n"] == [0.0, 0.0, 0.0]
    air = sim.air.update(sim.t_s, sim.pos_enu_m)
    assert sample["air_vel_enu_mps"] == list(air)
    acc = make_derivative(p)(sim.state, (0.0,) * 4, air)[3:6]
    thrust = frames.quat_rotate(sim.quat_wxyz_enu_flu, (0.0, 0.0, sim.rotor_inputs()[0]))
    m, g = p.airframe.mass_kg, p.airframe.gravity_mps2
    expected = [m * a - t + (m * g if i == 2 else 0.0) for i, (a, t) in enumerate(zip(acc, thrust))]
    assert sample["drag_enu_n"] == sample["force_enu_n"] == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert math.hypot(*sample["drag_enu_n"][:2]) > 0.05
