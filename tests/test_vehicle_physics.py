"""The dynamics core against physics: equilibria, exact solutions, invariants, signs, convergence order."""
import math

import numpy as np
import pytest

from vehicle import Params, Simulation, hover_rotor_speed_radps, hover_voltage_v
from vehicle import frames


def run(sim: Simulation, volts, frames_n: int) -> Simulation:
    for _ in range(frames_n):
        sim.step(volts)
    return sim


def test_paper_hover_numbers():
    """docs/model.md section 4: W_h = 620.61 rad/s, V_h = 2.1398 V, m g = 4.5911 N, tau = 0.161 s."""
    a = Params().airframe
    assert hover_rotor_speed_radps(a) == pytest.approx(620.61, abs=0.005)
    assert hover_voltage_v(a) == pytest.approx(2.1398, abs=0.00005)
    assert a.mass_kg * a.gravity_mps2 == pytest.approx(4.5911, abs=0.00005)
    assert 1.0 / (2.0 * a.motor_am2_per_rad * hover_rotor_speed_radps(a)) == pytest.approx(0.161, abs=0.0005)


@pytest.mark.parametrize("frame", ["plus", "x"])
@pytest.mark.parametrize("attitude", ["quaternion", "euler"])
def test_hover_stays_put(hover_params, frame, attitude):
    p = hover_params.replace("airframe", frame=frame).replace("integration", attitude=attitude)
    sim = run(Simulation(p), (hover_voltage_v(p.airframe),) * 4, 1000)
    assert sim.t_s == pytest.approx(10.0)
    assert np.max(np.abs(np.subtract(sim.pos_enu_m, (0.0, 0.0, 1.0)))) < 1e-9
    assert np.max(np.abs(sim.euler_rad)) < 1e-9
    assert sim.specific_force_flu == pytest.approx((0.0, 0.0, p.airframe.gravity_mps2), abs=1e-9)


def test_free_fall_is_exact():
    """Motors off, rotors stopped: z = z0 - g t^2 / 2, which RK4 integrates exactly."""
    p = Params().replace("initial", pos_enu_m=(1.0, 2.0, 100.0), vel_enu_mps=(0.5, 0.0, 0.0))
    sim = run(Simulation(p), (0.0,) * 4, 300)
    t, g = sim.t_s, p.airframe.gravity_mps2
    assert sim.pos_enu_m == pytest.approx((1.0 + 0.5 * t, 2.0, 100.0 - 0.5 * g * t * t), abs=1e-10)
    assert sim.specific_force_flu == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def _manoeuvre(h_s: float, attitude: str = "quaternion", t_end_s: float = 2.0) -> Simulation:
    """A non-trivial open-loop manoeuvre: uneven voltages, initial rates and speed, ground off."""
    p = Params().replace("ground", enabled=False).replace(
        "initial", pos_enu_m=(0.0, 0.0, 5.0), vel_enu_mps=(0.3, -0.2, 0.1), euler_rad=(0.1, -0.05, 0.3),
        rates_radps_flu=(0.4, -0.3, 0.2), rotor_radps=(600.0, 640.0, 610.0, 630.0)).replace(
        "integration", dt_s=0.04, h_s=h_s, attitude=attitude)
    sim = Simulation(p)
    vh = hover_voltage_v(p.airframe)
    for k in range(round(t_end_s / 0.04)):
        sim.step((vh * (1.0 + 0.04 * math.sin(0.3 * k)), vh * 1.01, vh * 0.99, vh * (1.0 + 0.03 * math.cos(0.2 * k))))
    return sim


def _manoeuvre_state(h_s: float) -> np.ndarray:
    return np.array(_manoeuvre(h_s).state)


def test_rk4_is_fourth_order():
    """Halving h divides the error by 2^4 = 16 (+- 20 %)."""
    ref = _manoeuvre_state(0.04 / 64)
    e1 = np.max(np.abs(_manoeuvre_state(0.01) - ref))
    e2 = np.max(np.abs(_manoeuvre_state(0.005) - ref))
    assert e1 > 1e-12, "the manoeuvre must be hard enough to show an error"
    assert 16 * 0.8 <= e1 / e2 <= 16 * 1.2


def test_quaternion_and_euler_forms_agree():
    """Both kinematic forms describe the same motion far from the Euler singularity."""
    q_form = _manoeuvre(0.001, "quaternion", 10.0)
    e_form = _manoeuvre(0.001, "euler", 10.0)
    for view in ("pos_enu_m", "vel_enu_mps", "rates_radps_flu", "rotor_radps"):
        assert np.max(np.abs(np.subtract(getattr(q_form, view), getattr(e_form, view)))) < 1e-9, view
    # the Euler angles: from the quaternion in one form, integrated in the other
    assert np.max(np.abs(frames.wrap_pi(np.subtract(q_form.euler_rad, e_form.euler_rad)))) < 1e-9


def _final(frame: str, volts_scale) -> Simulation:
    p = Params().replace("initial", pos_enu_m=(0.0, 0.0, 1.0),
                         rotor_radps=(hover_rotor_speed_radps(Params().airframe),) * 4).replace("airframe", frame=frame)
    vh = hover_voltage_v(p.airframe)
    return run(Simulation(p), tuple(vh * s for s in volts_scale), 100)


@pytest.mark.parametrize("frame, boost, expect", [
    # paper plus frame, rotors 1..4 = indices 0..3
    ("plus", (1, 1, 1, 1.05), "roll+ y-"),     # rotor 4 (left) over rotor 2 (right)
    ("plus", (1, 1.05, 1, 1), "roll- y+"),
    ("plus", (1, 1, 1.05, 1), "pitch+ x+"),    # rotor 3 (rear) over rotor 1 (front): nose down
    ("plus", (1.05, 1, 1, 1), "pitch- x-"),
    ("plus", (1, 1.02, 1, 1.02), "yaw+"),      # clockwise rotors 2, 4 over 1, 3
    # PX4 quad-x: 0 front-right CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW
    ("x", (1, 1.05, 1.05, 1), "roll+ y-"),     # left side (1, 2) up
    ("x", (1.05, 1, 1, 1.05), "roll- y+"),
    ("x", (1, 1.05, 1, 1.05), "pitch+ x+"),    # rear (1, 3) up: nose down
    ("x", (1.05, 1, 1.05, 1), "pitch- x-"),
    ("x", (1, 1, 1.02, 1.02), "yaw+"),         # clockwise rotors 2, 3
    ("x", (1.02, 1.02, 1, 1), "yaw-"),
])
def test_signs(frame, boost, expect):
    sim = _final(frame, boost)
    roll, pitch, yaw = sim.euler_rad
    x, y, _ = sim.pos_enu_m
    checks = {"roll+": roll > 0.01, "roll-": roll < -0.01, "pitch+": pitch > 0.01, "pitch-": pitch < -0.01,
              "yaw+": yaw > 0.01, "yaw-": yaw < -0.01, "y-": y < -0.01, "y+": y > 0.01, "x+": x > 0.01, "x-": x < -0.01}
    for word in expect.split():
        assert checks[word], (word, sim.euler_rad, sim.pos_enu_m)
    if expect.startswith("yaw"):
        assert abs(roll) < 1e-9 and abs(pitch) < 1e-9 and abs(x) < 1e-9 and abs(y) < 1e-9


def _angular_momentum_world(sim: Simulation, jr: float, with_rotors: bool = True):
    a = sim.params.airframe
    p, q, r = sim.rates_radps_flu
    w1, w2, w3, w4 = sim.rotor_radps
    wr = w1 - w2 + w3 - w4
    body = (a.ixx_kgm2 * p, a.iyy_kgm2 * q, a.izz_kgm2 * r + (jr * wr if with_rotors else 0.0))
    return np.array(frames.quat_rotate(sim.quat_wxyz_enu_flu, body))


def test_gyroscopic_term_conserves_total_angular_momentum():
    """d = 0 and frozen rotors (Am2 = Bm = 0), W1 = W3 != W2 = W4: no torque, Wr != 0.
    The total angular momentum R (I w + Jr Wr e3) is then conserved; I w alone is not."""
    rng = np.random.default_rng(7)
    base = Params()
    p = base.replace("airframe", drag_coeff_d=0.0, motor_am2_per_rad=0.0, motor_bm_radps2_per_v=0.0).replace(
        "ground", enabled=False).replace("initial", pos_enu_m=(0.0, 0.0, 1000.0),
                                         rates_radps_flu=tuple(rng.uniform(-2.0, 2.0, 3)),
                                         rotor_radps=(900.0, 300.0, 900.0, 300.0)).replace(
        "integration", h_s=0.0025)  # Jr Wr / Ixx = 8 rad/s of precession: a finer step
    sim = Simulation(p)
    jr = p.airframe.rotor_inertia_kgm2
    l0, body0 = _angular_momentum_world(sim, jr), _angular_momentum_world(sim, jr, with_rotors=False)
    run(sim, (0.0,) * 4, 1000)
    assert sim.rotor_radps == (900.0, 300.0, 900.0, 300.0)
    assert np.linalg.norm(_angular_momentum_world(sim, jr) - l0) < 1e-9 * np.linalg.norm(l0)
    assert np.linalg.norm(_angular_momentum_world(sim, jr, with_rotors=False) - body0) > 1e-4 * np.linalg.norm(body0)


def test_motor_clamps_and_time_constant(hover_params):
    """Voltages clamp to [Vmin, Vmax]; the speed approaches sqrt(Bm V / Am2) with the hover time
    constant 1 / (2 Am2 W_h) for a small step."""
    a = hover_params.airframe
    sim = Simulation(hover_params.replace("ground", enabled=False))
    sim.step((-5.0, 100.0, float(a.vmax_v), 0.0))
    assert sim.volts_v == (a.vmin_v, a.vmax_v, a.vmax_v, a.vmin_v)
    vh = hover_voltage_v(a)
    sim = Simulation(hover_params.replace("ground", enabled=False).replace("integration", dt_s=0.001, h_s=0.001))
    w_h = hover_rotor_speed_radps(a)
    v_new = vh * 1.002
    w_inf = math.sqrt(a.motor_bm_radps2_per_v * v_new / a.motor_am2_per_rad)
    tau = 1.0 / (2.0 * a.motor_am2_per_rad * w_h)
    run(sim, (v_new,) * 4, round(tau / 0.001))
    frac = (sim.rotor_radps[0] - w_h) / (w_inf - w_h)
    assert frac == pytest.approx(1.0 - math.exp(-1.0), abs=0.005)
    sim = Simulation(hover_params.replace("ground", enabled=False))
    run(sim, (a.vmax_v,) * 4, 300)
    assert max(sim.rotor_radps) <= a.wmax_radps


def test_batch_equals_single_runs_bit_for_bit(hover_params):
    """N vehicles in one batch, each with its own voltages and wind seed, equal N single runs."""
    p = hover_params.replace("wind", enabled=True)
    vh = hover_voltage_v(p.airframe)
    seeds = [3, 11, 42]
    scales = np.array([[1.0, 1.01, 0.99, 1.0], [1.02, 1.0, 1.0, 0.98], [1.0, 1.0, 1.0, 1.0]])
    batch = Simulation(p, n=3, seeds=seeds)
    for k in range(300):
        batch.step(tuple(vh * scales[:, i] * (1 + 0.01 * math.sin(0.05 * k)) for i in range(4)))
    for j, seed in enumerate(seeds):
        single = Simulation(p.replace("wind", seed=seed))
        for k in range(300):
            single.step(tuple(vh * scales[j, i] * (1 + 0.01 * math.sin(0.05 * k)) for i in range(4)))
        assert tuple(c[j] for c in batch.state) == single.state


def test_determinism(hover_params):
    p = hover_params.replace("wind", enabled=True, seed=5)
    vh = hover_voltage_v(p.airframe)

    def trajectory():
        sim = Simulation(p)
        out = []
        for k in range(500):
            sim.step((vh * 1.01, vh, vh * 0.995, vh))
            out.append(sim.state)
        return out

    assert trajectory() == trajectory()


def test_ground_contact_lands_and_rests():
    """A touchdown at 1 m/s with motors off, sliding: the shock shows in the specific force, the
    vehicle never sinks visibly (> 5 mm) below the plane and comes to rest at the static sink m g / k."""
    p = Params().replace("initial", pos_enu_m=(0.0, 0.0, 0.02), vel_enu_mps=(0.4, 0.0, -1.0),
                         rates_radps_flu=(0.0, 0.0, 1.0))
    sim = Simulation(p)
    lowest, peak_fz = 0.0, 0.0
    for _ in range(500):
        sim.step((0.0,) * 4)
        lowest = min(lowest, sim.pos_enu_m[2])
        peak_fz = max(peak_fz, sim.specific_force_flu[2])
    g, k = p.airframe.gravity_mps2, p.ground.stiffness_npm
    assert lowest > -0.005
    assert peak_fz > 3 * g, "the touchdown shock must be felt by an accelerometer"
    assert sim.pos_enu_m[2] == pytest.approx(-p.airframe.mass_kg * g / k, rel=1e-3)
    assert np.max(np.abs(sim.vel_enu_mps)) < 1e-6
    assert np.max(np.abs(sim.rates_radps_flu)) < 1e-3
    assert sim.specific_force_flu == pytest.approx((0.0, 0.0, g), abs=1e-5)


def test_ground_contact_survives_a_crash():
    """A tumbling vehicle at full voltage on one side hits the ground: the state stays finite and
    above -5 cm (the contact never makes RK4 unstable)."""
    p = Params().replace("initial", pos_enu_m=(0.0, 0.0, 2.0), rotor_radps=(800.0,) * 4)
    sim = Simulation(p)
    for _ in range(500):
        sim.step((16.8, 0.0, 16.8, 16.8))
        assert np.all(np.isfinite(sim.state))
        assert sim.pos_enu_m[2] > -0.05


def test_ground_contact_is_absent_in_flight(hover_params):
    """Above the plane the contact model changes nothing, bit for bit."""
    vh = hover_voltage_v(hover_params.airframe)
    volts = (vh * 1.04, vh * 1.03, vh * 1.02, vh * 1.03)
    on = run(Simulation(hover_params), volts, 100)
    off = run(Simulation(hover_params.replace("ground", enabled=False)), volts, 100)
    assert max(np.abs(on.euler_rad)) > 0.05
    assert min(on.pos_enu_m[2], off.pos_enu_m[2]) > 0.1
    assert on.state == off.state


def test_non_finite_voltage_is_refused_and_changes_nothing(hover_params):
    sim = Simulation(hover_params)
    before = sim.state
    with pytest.raises(ValueError, match="finite"):
        sim.step((float("nan"), 2.0, 2.0, 2.0))
    assert sim.state == before and sim.k == 0


def test_frame_longer_than_substep_is_split_evenly(hover_params):
    """dt = 0.01 s with h = 0.004 s runs three substeps of 1/300 s; h >= dt runs one."""
    assert hover_params.replace("integration", h_s=0.004).integration.substeps == 3
    assert hover_params.replace("integration", dt_s=0.004).integration.substeps == 1
