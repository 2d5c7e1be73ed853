"""The closed-loop pieces against physics: the motor inversion, the force observer, convergence,
batch against single, the take-off with ground contact."""
import numpy as np
import pytest

from gcs_scripts.control import flying, missions, motor, results
from gcs_scripts.control.geometric import GeometricController
from gcs_scripts.control.observer import ForceObserver
from vehicle import Simulation
from vehicle.integrator import rk4_step

AM2, T = 0.005, 0.01


@pytest.mark.parametrize("w0, w1", [(620.61, 620.61), (620.0, 630.0), (620.0, 600.0), (0.0, 100.0),
                                    (1200.0, 1290.0), (620.0, 500.0)])
def test_the_motor_inversion_reaches_the_wanted_speed_over_one_frame(w0, w1):
    drive = motor.drive_for_speed(w0, w1, AM2, T)
    assert motor.speed_after(w0, drive, AM2, T) == pytest.approx(w1, rel=1e-15, abs=1e-12)
    # the closed form is the ODE's solution: 1000 RK4 steps of T / 1000 agree to 1e-12
    w = w0
    f = lambda s, c, _: (c - AM2 * s[0] * s[0],)
    for _ in range(1000):
        w = rk4_step(f, (w,), T / 1000, drive, None)[0]
    assert w == pytest.approx(w1, rel=1e-12)


def test_the_impulse_of_the_squared_speed_is_the_integral():
    w0, drive = 600.0, 2000.0
    ts = np.linspace(0.0, T, 2001)
    ws = np.array([motor.speed_after(w0, drive, AM2, t) if t > 0 else w0 for t in ts])
    integral = np.sum((ws[1:] ** 2 + ws[:-1] ** 2) / 2 * np.diff(ts))
    assert motor.squared_speed_impulse(w0, ws[-1], drive, AM2, T) == pytest.approx(integral, rel=1e-8)


class ConstantForce:
    """A wind field blowing a constant force, N, ENU."""

    def __init__(self, force):
        self.force = force

    def force_enu(self, t_s):
        return self.force

    def advance(self):
        pass


def test_the_observer_recovers_a_constant_external_force():
    params = missions.build("line").params
    sim = Simulation(params)
    sim.wind = ConstantForce((0.05, -0.03, 0.02))
    observer = ForceObserver(params, 100.0)
    before = flying.exact_state(sim)
    for _ in range(50):  # open loop at the initial voltages: the force is the only unknown
        sim.step((2.14,) * 4)
        after = flying.exact_state(sim)
        estimate = observer.update(before, after)
        before = after
    assert estimate == pytest.approx((0.05, -0.03, 0.02), abs=1e-6)


def test_the_closed_loop_converges_from_an_initial_offset():
    mission = missions.build("line")
    start = mission.params.replace("initial", pos_enu_m=(0.05, -0.04, 1.03))
    mission = missions.Mission("line", start, mission.reference, 300, None)
    flown = flying.fly_mission_offline(mission, GeometricController(mission.params))
    e = np.linalg.norm(flown.pos_enu_m - mission.reference_enu_m, axis=1)
    assert e[0] > 0.07 and e[100] < e[0] / 10 and e[-1] < 1e-4


def test_a_batch_member_flies_the_single_vehicle_bit_for_bit():
    mission = missions.build("circle", wind=True, seed=7).shortened(150)
    controller = GeometricController(mission.params)
    single = flying.fly_mission_offline(mission, controller, wire_state=True)
    batch = flying.fly_mission_offline(mission, controller, seeds=[5, 7, 9], wire_state=True)
    assert np.array_equal(single.pos_enu_m, batch.pos_enu_m[..., 1])
    assert np.array_equal(single.wanted_v, batch.wanted_v[..., 1])
    assert not np.array_equal(batch.pos_enu_m[..., 0], batch.pos_enu_m[..., 1])


def test_takeoff_holds_and_lands_softly_with_wind():
    mission = missions.build("takeoff", wind=True, seed=2)
    r = results.flight_metrics(mission, flying.fly_mission_offline(mission, GeometricController(mission.params)))
    assert r["hold_rms_m"] < 0.01 and r["touchdown_mps"] < 0.1 and r["bounce_m"] < 0.02 and r["clamped_frames"] == 0
