"""The references, the flatness inversion and the per-frame feedforward, checked against the model."""
import math

import numpy as np
import pytest

from gcs_scripts.openloop import scenarios
from gcs_scripts.openloop.feedforward import feedforward
from gcs_scripts.openloop.flatness import LimitError, flat_state
from gcs_scripts.openloop.schedule import fly_schedule_offline
from gcs_scripts.metrics import tracking_metrics
from gcs_scripts.references import Circle, Line, smoothstep7
from vehicle import Params, Simulation, frames
from vehicle import state_layout
from vehicle.model import make_derivative


@pytest.mark.parametrize("ref", [Line(), Circle()], ids=["line", "circle"])
def test_each_derivative_is_the_slope_of_the_one_below(ref):
    t = np.linspace(0.3, 13.7, 25)
    h = 1e-4
    d, plus, minus = ref.derivatives(t), ref.derivatives(t + h), ref.derivatives(t - h)
    for k in range(4):
        slope = (plus[k] - minus[k]) / (2 * h)
        assert np.allclose(slope, d[k + 1], rtol=0, atol=1e-7 * max(1.0, np.abs(d[k + 1]).max()))


def test_smoothstep_rests_at_both_ends_with_three_zero_derivatives():
    s = smoothstep7(np.array([0.0, 1.0, -0.5, 1.5]))
    assert np.array_equal(s[0], [0.0, 1.0, 0.0, 1.0])
    assert np.array_equal(s[1:4], np.zeros((3, 4)))
    assert s[4, 0] == 840.0 and s[4, 1] == 0.0  # the snap jumps at u = 0 (right-continuous)


def _model_state(layout, fs, k):
    """The flat state of sample k as the model's state, by component name."""
    return layout.pack(pos_enu_m=fs.pos_enu_m[k], vel_enu_mps=fs.vel_enu_mps[k],
                       attitude=tuple(float(c) for c in frames.euler_to_quat(*fs.euler_rad[k])),
                       rates_radps_flu=fs.rates_radps_flu[k], rotor_radps=fs.rotor_radps[k])


@pytest.mark.parametrize("frame", ["plus", "x"])
@pytest.mark.parametrize("ref", [Line(), Circle()], ids=["line", "circle"])
def test_flat_inputs_give_the_reference_acceleration_and_angular_acceleration_in_the_model(ref, frame):
    """Feed the flat state and rotor speeds to the model's own equations (gyroscopic term included)."""
    p = Params().replace("airframe", frame=frame).replace("ground", enabled=False)
    f = make_derivative(p)
    layout = state_layout(p)
    at = layout.slices
    t = np.linspace(0.5, 13.5, 9)
    fs = flat_state(ref, p, t)
    acc = ref.derivatives(t)[2]
    eps = 1e-6
    euler_rate = (flat_state(ref, p, t + eps).euler_rad - flat_state(ref, p, t - eps).euler_rad) / (2 * eps)
    for k in range(len(t)):
        ds = f(_model_state(layout, fs, k), (0.0,) * 4, (0.0, 0.0, 0.0))
        assert np.allclose(ds[at["vel_enu_mps"]], acc[k], rtol=0, atol=1e-12)
        assert np.allclose(ds[at["rates_radps_flu"]], fs.rates_dot_radps2_flu[k], rtol=0, atol=1e-11)
        # the body rates are the ones the attitude kinematics need: qdot = 1/2 q (0, omega)
        q_dot = np.array(ds[at["attitude"]])
        q0 = np.array(frames.euler_to_quat(*fs.euler_rad[k]))
        q_from_euler = (np.array(frames.euler_to_quat(*(fs.euler_rad[k] + eps * euler_rate[k]))) - q0) / eps
        assert np.allclose(q_dot, q_from_euler, rtol=0, atol=1e-7)


@pytest.mark.parametrize("name", ["line", "circle"])
def test_feedforward_flies_the_reference_within_a_micrometre_offline(name):
    plan = scenarios.build(name)
    h = fly_schedule_offline(plan)
    m = tracking_metrics(h.pos_enu_m, plan.reference_enu_m)
    assert m["rms_m"] <= 1e-6 and m["max_m"] <= 2e-6  # the issue asks <= 1 mm; we measure 10 nm / 0.2 um
    assert plan.clamped_frames == 0


def test_predicted_rotor_speeds_are_the_simulated_ones_bit_for_bit():
    p = Params().replace("ground", enabled=False)
    ff = feedforward(Circle(), p, 300)
    sim = Simulation(ff.params)
    for k, volts in enumerate(ff.volts_v):
        assert sim.rotor_radps == tuple(ff.rotor_radps[k])
        sim.step(tuple(volts))


def test_midpoint_voltages_are_what_the_frame_inversion_improves_on():
    """The plain inverse motor model with dW/dt at each frame's midpoint leaves tens of micrometres
    (float64 voltages, float64 initial state: the most favourable case for it)."""
    p = Params().replace("ground", enabled=False)
    a, dt, n = p.airframe, p.integration.dt_s, 1400
    at_k = flat_state(Line(), p, np.arange(n + 1) * dt)
    w_mid = flat_state(Line(), p, (np.arange(n) + 0.5) * dt).rotor_radps
    volts = (np.diff(at_k.rotor_radps, axis=0) / dt + a.motor_am2_per_rad * w_mid ** 2) / a.motor_bm_radps2_per_v
    sim = Simulation(p.replace("initial", pos_enu_m=tuple(at_k.pos_enu_m[0]), rotor_radps=tuple(at_k.rotor_radps[0])))
    pos = [sim.pos_enu_m]
    for v in volts:
        sim.step(tuple(v))
        pos.append(sim.pos_enu_m)
    rms = tracking_metrics(np.array(pos), at_k.pos_enu_m)["rms_m"]
    assert 1e-5 < rms < 1e-4


def test_a_reference_beyond_the_tilt_limit_is_refused():
    with pytest.raises(LimitError, match="deg of tilt"):
        flat_state(Circle(period_s=2.0), Params(), np.linspace(0, 2, 50))


def test_a_reference_below_the_thrust_limit_is_refused():
    drop = Line(start_enu_m=(0, 0, 10), end_enu_m=(0, 0, 0), duration_s=2.8)  # 0.96 g downwards
    with pytest.raises(LimitError, match="m g"):
        flat_state(drop, Params(), np.linspace(0, 2.8, 200))


def test_a_reference_beyond_the_rotor_speed_limit_is_refused():
    with pytest.raises(LimitError, match="rotor 1 at 620.6 rad/s"):
        flat_state(Line(), Params().replace("airframe", wmax_radps=600.0), np.linspace(0, 1, 5))


def test_voltages_beyond_vmax_are_clamped_and_counted():
    hover = 2.1398
    p = Params().replace("airframe", vmax_v=hover * 1.001).replace("ground", enabled=False)
    ff = feedforward(Line(), p, 1400)
    assert ff.clamped_frames > 0
    assert ff.volts_v.max() <= p.airframe.vmax_v
    assert math.isclose(ff.volts_v.max(), p.airframe.vmax_v, rel_tol=1e-7)


@pytest.mark.parametrize("name", scenarios.NATURAL)
def test_a_verdict_fails_on_a_response_the_model_does_not_predict(name):
    plan = scenarios.build(name)
    h = fly_schedule_offline(plan)
    assert scenarios.verdict(plan, h)[0]
    backwards = type(h)(h.t_s, h.pos_enu_m, h.vel_enu_mps, -h.euler_rad, -h.rates_radps_flu,
                        h.rotor_radps * 1.05, h.volts_v)
    ok, text = scenarios.verdict(plan, backwards)
    assert not ok and "NOT as the model predicts" in text
