"""The LiPo battery against its closed forms, and its MAVLink and Zenoh reports (docs/model.md section 15)."""

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl.core import VehicleCore
from sitl.geo import Home
from sitl.zenoh_samples import motors_sample
from vehicle import Params, Simulation, hover_rotor_speed_radps, hover_voltage_v
from vehicle.battery import OCV_CELL_V, SOC_POINTS, make_current, make_ocv, soc_rate_per_a
from vehicle.integrator import rk4_step
from vehicle.model import FLOAT


class NullTelemetry:
    def frame(self, sim): pass
    def params(self, values): pass
    def event(self, kind, text): pass


def test_constant_current_follows_ocv_minus_ir_and_counts_coulombs_exactly():
    b = Params().battery.__class__(enabled=True, cells=4, capacity_mah=2200.0, r_int_ohm=0.05)
    ocv = make_ocv(b, batch=False)
    amps, h = 10.0, 0.01
    rate = soc_rate_per_a(b)
    soc = (1.0,)
    for k in range(1, 36001):                                      # 360 s at 10 A: 1000 mAh
        soc = rk4_step(lambda s, d, e: (rate * amps,), soc, h, None, None)
        if k % 3600 == 0:
            consumed = (1.0 - soc[0]) * b.capacity_mah
            assert consumed == pytest.approx(amps * k * h / 3.6, rel=1e-11)
            expect_ocv = 4 * np.interp(soc[0], SOC_POINTS, OCV_CELL_V)
            assert ocv(soc[0]) - amps * b.r_int_ohm == pytest.approx(expect_ocv - 0.5, rel=1e-12)
    assert [ocv(s) for s in SOC_POINTS] == pytest.approx([4 * v for v in OCV_CELL_V], rel=1e-15)


def test_current_solves_the_power_balance():
    b = Params().battery.__class__(r_int_ohm=0.05)
    current = make_current(b, FLOAT)
    for ocv, power in ((16.8, 100.0), (14.0, 300.0), (13.0, 0.0)):
        i = current(ocv, power)
        assert (ocv - i * b.r_int_ohm) * i == pytest.approx(power, rel=1e-12, abs=1e-12)
    assert current(16.8, 1e6) == pytest.approx(16.8 / (2 * 0.05))   # past the pack's maximum power


def _battery_hover(**battery) -> Params:
    p = Params().replace("ground", enabled=False)
    wh = hover_rotor_speed_radps(p.airframe)
    return p.replace("battery", enabled=True, **battery).replace("initial", pos_enu_m=(0.0, 0.0, 10.0),
                                                                  rotor_radps=(wh,) * 4)


def test_in_flight_the_charge_is_the_integral_of_the_current_and_the_voltage_sags():
    p = _battery_hover(capacity_mah=300.0, r_int_ohm=0.08)
    sim = Simulation(p)
    v0, i0, _ = sim.battery
    wh = hover_rotor_speed_radps(p.airframe)
    power = 4 * p.airframe.drag_coeff_d * wh ** 3 / p.battery.efficiency
    assert v0 * i0 == pytest.approx(power, rel=1e-12)
    assert v0 == pytest.approx(16.8 - i0 * 0.08, rel=1e-12)
    duty = hover_voltage_v(p.airframe) / v0 * p.airframe.vmax_v       # a command read as duty c = V / Vmax
    charge, trapezoid, last = 0.0, 0.0, i0
    for _ in range(3000):
        sim.step((duty,) * 4)
        v, i, soc = sim.battery
        charge += last * 0.01                  # the current at each step's start, held over it
        trapezoid += 0.5 * (last + i) * 0.01   # the integral of the current, to O(h^2)
        last = i
    assert sim.battery_consumed_mah == pytest.approx(charge / 3.6, rel=1e-10)
    # the hold's whole error against the integral: h/2 (I(T) - I(0)) (docs/model.md section 15)
    assert trapezoid - charge == pytest.approx(0.5 * 0.01 * (last - i0), rel=1e-6)
    assert abs(trapezoid - charge) < 1e-5 * charge
    assert v < v0                                                       # the pack drains: the same duty...
    assert sim.pos_enu_m[2] < 10.0 - 0.1                               # ...gives less thrust
    assert sim.volts_v[0] == pytest.approx(duty / 16.8 * v, rel=1e-12)


@pytest.mark.parametrize("duty, seconds, bounds", [
    (lambda k: 2.1397651 / 16.47, 30, (5e-4, 6e-4, 4e-6)),            # hover, sinking as the pack drains
    (lambda k: 0.45 if k // 100 % 2 == 0 else 0.05, 10, (1.5, 1.2e-3, 1.2e-3)),  # steps every second
])
def test_the_held_terminal_voltage_stays_within_its_bound_of_a_stagewise_battery(duty, seconds, bounds):
    """The pack's terminal voltage held over each step (docs/model.md section 15) against RK4 with
    the battery evaluated at every stage: rotor speeds [rad/s], height (of the distance climbed) and
    charge drawn (of itself) within the documented figures."""
    from vehicle.model import make_constraint, make_derivative
    p = _battery_hover()
    sim, f, constrain = Simulation(p), make_derivative(p), make_constraint(p)
    s, worst_w, currents = sim.state, 0.0, []
    for k in range(100 * seconds):
        sim.step((duty(k) * p.airframe.vmax_v,) * 4)
        s = constrain(rk4_step(f, s, 0.01, (duty(k),) * 4, (0.0, 0.0, 0.0)))
        worst_w = max(worst_w, max(abs(a - b) for a, b in zip(sim.rotor_radps, s[13:17])))
        currents.append(sim.battery[1])
    assert worst_w < bounds[0]
    assert abs(sim.pos_enu_m[2] - s[2]) < bounds[1] * max(abs(s[2] - 10.0), 1.0)
    assert abs(sim.state[17] - s[17]) < bounds[2] * (1.0 - s[17])
    assert max(currents) < 55.0


def test_sys_status_and_battery_status_report_the_pack():
    core = VehicleCore(_battery_hover(r_int_ohm=0.05), Home(), 1, NullTelemetry())
    for _ in range(100):
        core.step((2.3,) * 4)
    v, i, soc = core.sim.battery
    s = core.message(mavlink2.MAVLINK_MSG_ID_SYS_STATUS)
    assert s.voltage_battery == round(v * 1000) and s.current_battery == round(i * 100)
    assert s.battery_remaining == round(100 * soc) and s.onboard_control_sensors_present & mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
    b = core.message(mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS)
    assert b.voltages[:4] == [round(v / 4 * 1000)] * 4 and b.voltages[4] == 65535
    assert b.current_consumed == round(core.sim.battery_consumed_mah) and b.current_battery == round(i * 100)
    m = motors_sample(core.sim, "1")
    assert m["battery_v"] == v and m["battery_a"] == i and m["battery_consumed_mah"] > 0
    off = VehicleCore(Params(), Home(), 1, NullTelemetry())
    assert off.message(mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS) is None
    assert off.message(mavlink2.MAVLINK_MSG_ID_SYS_STATUS).voltage_battery == 65535
    assert "battery_v" not in motors_sample(off.sim, "1")
