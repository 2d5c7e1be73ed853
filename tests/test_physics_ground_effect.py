"""Ground effect against the Cheeseman-Bennett closed form (docs/model.md section 16)."""
import math

import pytest

from vehicle import Params, Simulation, hover_rotor_speed_radps, hover_voltage_v
from vehicle.ground_effect import gain_closed_form, z_cap_m
from vehicle.model import make_derivative


def _params(z: float) -> Params:
    return Params().replace("ground_effect", enabled=True, rotor_radius_m=0.127).replace(
        "initial", pos_enu_m=(0.0, 0.0, z))


@pytest.mark.parametrize("z", [0.1, 0.2, 0.5, 1.0])
def test_hover_voltage_at_height_z_is_the_closed_form(z):
    p = _params(z)
    a = p.airframe
    closed = hover_voltage_v(a) * (1.0 - (0.127 / (4 * z)) ** 2)

    def az(volts):
        w = math.sqrt(a.motor_bm_radps2_per_v * volts / a.motor_am2_per_rad)   # the steady rotor speed
        q = p.replace("initial", rotor_radps=(w,) * 4)
        return make_derivative(q)(Simulation(q).state, (a.motor_bm_radps2_per_v * volts,) * 4, (0.0,) * 3)[5]

    lo, hi = 1.0, 3.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if az(mid) < 0 else (lo, mid)
    assert lo == pytest.approx(closed, rel=1e-9)
    w = math.sqrt(a.motor_bm_radps2_per_v * closed / a.motor_am2_per_rad)
    sim = Simulation(p.replace("initial", rotor_radps=(w,) * 4))
    for _ in range(200):
        sim.step((closed,) * 4)
    assert abs(sim.pos_enu_m[2] - z) < 1e-6                 # it hovers there


def test_gain_is_capped_and_vanishes_aloft():
    p = _params(0.0)
    assert gain_closed_form(p, 0.0) == pytest.approx(1.5) and gain_closed_form(p, z_cap_m(p) / 2) == pytest.approx(1.5)
    assert gain_closed_form(p, 10.0) - 1.0 < 1e-4
    wh = hover_rotor_speed_radps(p.airframe)
    q = p.replace("initial", pos_enu_m=(0.0, 0.0, 0.3), rotor_radps=(wh,) * 4)
    d = make_derivative(q)(Simulation(q).state, (0.0,) * 4, (0.0,) * 3)
    assert d[5] == pytest.approx(q.airframe.gravity_mps2 * (gain_closed_form(q, 0.3) - 1.0), rel=1e-12)
