"""The LiPo battery against its closed forms, and its MAVLink and Zenoh reports (docs/model.md section 15)."""
import math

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
    charge, last = 0.0, i0
    for _ in range(3000):
        sim.step((duty,) * 4)
        v, i, soc = sim.battery
        charge += 0.5 * (last + i) * 0.01
        last = i
    assert sim.battery_consumed_mah == pytest.approx(charge / 3.6, rel=1e-6)
    assert v < v0                                                       # the pack drains: the same duty...
    assert sim.pos_enu_m[2] < 10.0 - 0.1                               # ...gives less thrust
    assert sim.volts_v[0] == pytest.approx(duty / 16.8 * v, rel=1e-12)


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
