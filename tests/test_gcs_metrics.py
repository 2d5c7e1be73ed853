"""Metrics against hand-computed cases, the Monte Carlo summary, and the wire round trips."""
import math

import numpy as np
import pytest

from gcs_scripts import montecarlo
from gcs_scripts.openloop import scenarios
from gcs_scripts.metrics import attitude_maxima_deg, batch_metrics, position_error_m, tracking_metrics
from wire.controls import controls_from_volts, volts_from_controls, wire_volts
from wire.params import as_param_set
from vehicle import Airframe


def test_tracking_metrics_of_a_hand_computed_case():
    ref = np.zeros((3, 3))
    pos = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 4.0]])  # errors 0, 3, 5
    m = tracking_metrics(pos + 1.0, ref + 1.0)
    assert m == pytest.approx({"rms_m": math.sqrt(34.0 / 3.0), "max_m": 5.0, "final_m": 5.0}, rel=1e-15)
    assert np.array_equal(position_error_m(pos, ref), [0.0, 3.0, 5.0])


def test_max_error_need_not_be_the_final_one():
    pos = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.0, 1.0, 0.0]])
    assert tracking_metrics(pos, np.zeros((3, 3))) == pytest.approx({"rms_m": math.sqrt(5 / 3), "max_m": 2.0, "final_m": 1.0})


def test_batch_metrics_are_the_single_ones_per_member():
    rng = np.random.default_rng(1)
    pos, ref = rng.normal(size=(4, 11, 3)), rng.normal(size=(11, 3))
    batch = batch_metrics(pos, ref)
    for i in range(4):
        assert tracking_metrics(pos[i], ref) == {k: batch[k][i] for k in batch}


def test_attitude_maxima_are_of_the_absolute_angles_in_degrees():
    euler = np.radians([[1.0, -2.0, 0.5], [-3.0, 1.0, -0.25]])
    assert attitude_maxima_deg(euler) == pytest.approx({"max_roll_deg": 3.0, "max_pitch_deg": 2.0, "max_yaw_deg": 0.5})


def test_montecarlo_summary_and_rank():
    mc = montecarlo.MonteCarlo(np.arange(101), {"rms_m": np.arange(101.0)}, np.zeros((2, 101)))
    s = montecarlo.summary(mc)["rms_m"]
    assert (s["mean"], s["p5"], s["p50"], s["p95"]) == (50.0, 5.0, 50.0, 95.0)
    assert s["std"] == pytest.approx(np.sqrt(np.mean((np.arange(101) - 50.0) ** 2)))
    assert montecarlo.rank_percent(np.arange(100.0), 25.5) == 26.0


def test_volts_survive_the_float32_controls_to_half_an_ulp():
    a = Airframe()
    v = np.linspace(0.0, 16.8, 1001)
    c = controls_from_volts(v, a)
    assert c.dtype == np.float32
    back = volts_from_controls(c, a)
    assert np.all(np.abs(back - v) <= 16.8 * np.spacing(np.float32(1.0)) / 2)
    assert np.array_equal(wire_volts(back, a), back)  # what came over the wire goes again unchanged
    assert np.array_equal(volts_from_controls(controls_from_volts([-1.0, 20.0], a), a), [0.0, 16.8])


def test_as_param_set_is_the_shortest_decimal_of_the_float32():
    assert as_param_set([0.468, 620.6108412]) == (0.468, 620.61084)


def test_an_empty_flight_or_monte_carlo_is_refused():
    plan = scenarios.build("line", wind=True)
    with pytest.raises(ValueError, match="at least one frame, not 0"):
        plan.shortened(0)
    with pytest.raises(ValueError, match="at least one seed"):
        montecarlo.run(plan.shortened(5), [])
