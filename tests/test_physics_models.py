"""The models beyond the paper: off means the paper's model exactly; parameters validated; both
attitude forms agree with every model on (docs/model.md sections 13-16)."""
import numpy as np
import pytest

from vehicle import ParamError, Params, Simulation, hover_rotor_speed_radps, params_from_dict
from wire import params as wire_params


def _hover(p: Params) -> Params:
    wh = hover_rotor_speed_radps(p.airframe)
    return p.replace("initial", pos_enu_m=(0.0, 0.0, 2.0), rotor_radps=(wh,) * 4)


def _all_on(p: Params) -> Params:
    return (p.replace("air", model="air", speed_mps=3.0, dir_deg=200.0, turb_sigma_mps=0.5, profile="log",
                      gust_enabled=True, gust_t0_s=0.5)
            .replace("drag", cda_x_m2=0.02, cda_y_m2=0.03, cda_z_m2=0.05, rotor_coeff=1e-5)
            .replace("battery", enabled=True).replace("ground_effect", enabled=True))


@pytest.mark.parametrize("is_float", [True, False])
def test_a_change_of_values_compiles_nothing(is_float):
    """A PARAM_SET of values (mass, drag, pack) reuses the generated substep's code with new
    constants, and they act; a change of structure (a drag term from zero) compiles anew."""
    from vehicle.extended import build
    base = _all_on(_hover(Params()))
    heavier = (base.replace("airframe", mass_kg=0.6).replace("drag", cda_x_m2=0.03, cda_y_m2=0.04)
               .replace("battery", r_int_ohm=0.05, cells=6))
    (a, *_), (b, *_) = build(base, is_float), build(heavier, is_float)
    assert a is not b and a.__code__ is b.__code__
    state = Simulation(base).state if is_float else Simulation(base, n=2).state
    pack = build(base, is_float)[1](state)
    assert a(state, (0.2,) * 4, (1.0, 0.0, 0.0), pack)[5] != b(state, (0.2,) * 4, (1.0, 0.0, 0.0), pack)[5] \
        if is_float else (a(state, (0.2,) * 4, (1.0, 0.0, 0.0), pack)[5] != b(state, (0.2,) * 4, (1.0, 0.0, 0.0), pack)[5]).all()
    other = build(base.replace("drag", rotor_coeff=0.0), is_float)[0]
    assert other.__code__ is not a.__code__


def test_models_off_fly_bit_identical_whatever_their_other_parameters():
    """Parameters of switched-off models change nothing, bit for bit (with the paper's wind on)."""
    base = _hover(Params()).replace("wind", enabled=True)
    inert = (base.replace("air", speed_mps=7.0, turb_sigma_mps=2.0, gust_enabled=True, density_kgpm3=1.0)
             .replace("battery", cells=6, capacity_mah=5000.0).replace("ground_effect", rotor_radius_m=0.2))
    runs = []
    for p in (base, inert):
        sim = Simulation(p)
        for k in range(1200):
            sim.step((2.14 + 0.01 * np.sin(k / 50),) * 4)
        runs.append(sim.state)
    assert runs[0] == runs[1]


def test_quaternion_and_euler_forms_agree_with_every_model_on():
    ends = []
    for attitude in ("quaternion", "euler"):
        p = _all_on(_hover(Params()).replace("integration", attitude=attitude, h_s=0.005)
                    .replace("ground", enabled=False))
        sim = Simulation(p)
        for k in range(300):   # duty cycles of a pack at about 16.4 V: V_h = 2.14 V is 2.19 V commanded
            sim.step((2.195, 2.19, 2.187, 2.19 + 0.003 * np.sin(k / 30)))
        ends.append((sim.pos_enu_m, sim.euler_rad, sim.battery))
        assert max(map(abs, sim.euler_rad[:2])) > 0.05     # a manoeuvre, not a hover
    assert np.allclose(ends[0][0], ends[1][0], rtol=0, atol=1e-9)
    assert np.allclose(np.angle(np.exp(1j * np.subtract(ends[0][1], ends[1][1]))), 0.0, atol=1e-9)
    assert np.allclose(ends[0][2], ends[1][2], rtol=1e-12)


@pytest.mark.parametrize("data, words", [
    ({"air": {"model": "wind"}}, ["air.model"]),
    ({"air": {"profile": "cubic"}}, ["air.profile"]),
    ({"air": {"speed_mps": -1.0}}, ["air.speed_mps", "[0, 100]"]),
    ({"air": {"turb_alt_m": 1000.0}}, ["air.turb_alt_m"]),
    ({"air": {"profile": "log", "roughness_m": 20.0}}, ["air.roughness_m"]),
    ({"drag": {"cda_x_m2": -0.1}}, ["drag.cda_x_m2"]),
    ({"battery": {"cells": 0}}, ["battery.cells"]),
    ({"battery": {"cells": 2.5}}, ["battery.cells", "integer"]),
    ({"battery": {"efficiency": 1.5}}, ["battery.efficiency"]),
    ({"battery": {"capacity_mah": 0.0}}, ["battery.capacity_mah", "[1, 1e+06]"]),
    ({"ground_effect": {"max_gain": 1.0}}, ["ground_effect.max_gain"]),
    ({"ground_effect": {"rotor_radius_m": 0.0}}, ["ground_effect.rotor_radius_m"]),
])
def test_parameters_are_validated(data, words):
    with pytest.raises(ParamError) as e:
        params_from_dict(data, "f.toml")
    assert all(w in str(e.value) for w in words + ["f.toml"])


@pytest.mark.parametrize("name, value, words", [
    ("WIND_TURB", -1.0, ["WIND_TURB", "outside", "m/s"]),
    ("WIND_MODEL", 2.0, ["WIND_MODEL", "outside"]),
    ("BAT_CELLS", 2.5, ["BAT_CELLS", "integer"]),
    ("DRAG_CDA_Z", 20.0, ["DRAG_CDA_Z", "m^2"]),
    ("ROTOR_RADIUS", 0.0, ["ROTOR_RADIUS"]),
])
def test_mavlink_parameters_are_validated(name, value, words):
    with pytest.raises(ParamError) as e:
        wire_params.with_value(Params(), name, value)
    assert all(w in str(e.value) for w in words)


def test_mavlink_names_of_the_issue_map_to_the_model():
    p = Params()
    for name, value, section, field, typed in [
            ("WIND_MODEL", 1, "air", "model", "air"), ("WIND_SPD", 5, "air", "speed_mps", 5.0),
            ("WIND_DIR", 90, "air", "dir_deg", 90.0), ("WIND_TURB", 1, "air", "turb_sigma_mps", 1.0),
            ("AIR_DENSITY", 1.1, "air", "density_kgpm3", 1.1), ("DRAG_CDA_X", 0.01, "drag", "cda_x_m2", 0.01),
            ("DRAG_CDA_Y", 0.01, "drag", "cda_y_m2", 0.01), ("DRAG_CDA_Z", 0.02, "drag", "cda_z_m2", 0.02),
            ("DRAG_ROTOR", 1e-5, "drag", "rotor_coeff", 1e-5), ("BAT_ENABLE", 1, "battery", "enabled", True),
            ("BAT_CELLS", 3, "battery", "cells", 3), ("BAT_CAPACITY", 1500, "battery", "capacity_mah", 1500.0),
            ("BAT_R_INT", 0.02, "battery", "r_int_ohm", 0.02), ("GND_EFFECT", 1, "ground_effect", "enabled", True),
            ("ROTOR_RADIUS", 0.1, "ground_effect", "rotor_radius_m", 0.1)]:
        q = wire_params.with_value(p, name, value)
        assert getattr(getattr(q, section), field) == typed
        spec = wire_params.BY_NAME[name]
        assert spec.unit and spec.doc and spec.apply in ("step", "reset")
    assert wire_params.BY_NAME["WIND_MODEL"].apply == wire_params.BY_NAME["BAT_ENABLE"].apply == "reset"


def test_reset_time_models_wait_for_the_reset():
    requested = wire_params.with_value(Params(), "BAT_ENABLE", 1.0)
    active = wire_params.split_active(requested, Params())
    assert not active.battery.enabled and requested.battery.enabled
