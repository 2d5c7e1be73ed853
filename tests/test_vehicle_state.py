"""The state's layout: components by name, their sizes and slices from the parameters; states built,
read and stepped by name."""
import math

import numpy as np
import pytest

from vehicle import (ParamError, Params, Simulation, StateLayout, frames, hover_rotor_speed_radps, hover_voltage_v,
                     initial_state, state_layout)
from vehicle.mixer import rotor_layout
from vehicle.model import make_derivative

NAMES = ("pos_enu_m", "vel_enu_mps", "attitude", "rates_radps_flu", "rotor_radps")


def _params(frame="plus", attitude="quaternion") -> Params:
    return Params().replace("airframe", frame=frame).replace("integration", attitude=attitude)


def _numbered(layout: StateLayout) -> dict:
    """Each component filled with distinct numbers: 100 k + i for entry i of component k."""
    return {name: tuple(100.0 * k + i for i in range(layout.sizes[name])) for k, name in enumerate(layout.names)}


@pytest.mark.parametrize("frame", ["plus", "x"])
@pytest.mark.parametrize("attitude, att_size", [("quaternion", 4), ("euler", 3)])
def test_layout_sizes_and_slices(frame, attitude, att_size):
    p = _params(frame, attitude)
    layout = state_layout(p)
    assert layout.names == NAMES and layout.attitude == attitude
    assert p.airframe.rotor_count == len(rotor_layout(frame, p.airframe.arm_length_m)) == 4
    e = 6 + att_size  # the attitude's end
    assert layout.slices == {"pos_enu_m": slice(0, 3), "vel_enu_mps": slice(3, 6), "attitude": slice(6, e),
                             "rates_radps_flu": slice(e, e + 3), "rotor_radps": slice(e + 3, e + 7)}
    assert layout.size == 13 + att_size == len(Simulation(p).state) == len(Simulation(p, n=3).state)
    assert Simulation(p).layout is layout


def test_any_components_tile_the_state_in_order():
    """A layout of other components (a size-1 one included, as a battery's charge would be)."""
    layout = StateLayout((("a", 2), ("charge", 1), ("b", 3)), "euler")
    assert layout.size == 6
    assert layout.slices == {"a": slice(0, 2), "charge": slice(2, 3), "b": slice(3, 6)}
    s = layout.pack(b=(3.0, 4.0, 5.0), a=(0.0, 1.0), charge=(2.0,))
    assert s == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
    assert layout.replacer("charge")(s, (-2.0,)) == (0.0, 1.0, -2.0, 3.0, 4.0, 5.0)


@pytest.mark.parametrize("attitude", ["quaternion", "euler"])
def test_a_state_built_by_name_reads_back_by_name(attitude):
    p = _params(attitude=attitude)
    layout = state_layout(p)
    parts = _numbered(layout)
    s = layout.pack(**parts)
    assert len(s) == layout.size and len(set(s)) == layout.size  # every entry placed once
    assert {name: s[layout.slices[name]] for name in layout.names} == parts
    sim = Simulation(p)
    sim.set_state(s)
    assert sim.state == s
    assert (sim.pos_enu_m, sim.vel_enu_mps, sim.rates_radps_flu, sim.rotor_radps) == (
        parts["pos_enu_m"], parts["vel_enu_mps"], parts["rates_radps_flu"], parts["rotor_radps"])
    assert (sim.quat_wxyz_enu_flu if attitude == "quaternion" else sim.euler_rad) == parts["attitude"]


def test_replacer_changes_only_the_named_components():
    layout = state_layout(Params())
    s = layout.pack(**_numbered(layout))
    new_att, new_rot = (1.0, 0.0, 0.0, 0.0), (7.0, 8.0, 9.0, 10.0)
    t = layout.replacer("rotor_radps", "attitude")(s, new_rot, new_att)
    assert t[layout.slices["attitude"]] == new_att and t[layout.slices["rotor_radps"]] == new_rot
    for name in ("pos_enu_m", "vel_enu_mps", "rates_radps_flu"):
        assert t[layout.slices[name]] == s[layout.slices[name]]


def test_wrong_components_are_refused():
    layout = state_layout(Params())
    parts = _numbered(layout)
    with pytest.raises(ValueError):
        layout.pack(**{**parts, "rotor_radps": (1.0, 2.0, 3.0)})  # three speeds for four rotors
    with pytest.raises(TypeError):
        layout.pack(**{k: v for k, v in parts.items() if k != "attitude"})
    with pytest.raises(KeyError, match="charge"):
        layout.replacer("charge")
    with pytest.raises(ValueError, match="17"):
        Simulation(Params()).set_state(layout.pack(**parts)[:-1])
    with pytest.raises(ParamError, match="initial.rotor_radps"):
        Params().replace("initial", rotor_radps=(600.0,) * 3)


@pytest.mark.parametrize("attitude", ["quaternion", "euler"])
def test_initial_state_holds_params_initial_by_name(attitude):
    p = _params(attitude=attitude).replace(
        "initial", pos_enu_m=(1.0, 2.0, 3.0), vel_enu_mps=(0.1, 0.2, 0.3), euler_rad=(0.1, -0.2, 0.3),
        rates_radps_flu=(0.4, 0.5, 0.6), rotor_radps=(500.0, 510.0, 520.0, 530.0))
    layout, s, ini = state_layout(p), initial_state(p), p.initial
    assert s[layout.slices["pos_enu_m"]] == ini.pos_enu_m and s[layout.slices["vel_enu_mps"]] == ini.vel_enu_mps
    assert s[layout.slices["rates_radps_flu"]] == ini.rates_radps_flu
    assert s[layout.slices["rotor_radps"]] == ini.rotor_radps
    att = s[layout.slices["attitude"]]
    euler = att if attitude == "euler" else frames.quat_to_euler(att)
    assert euler == pytest.approx(ini.euler_rad, abs=1e-15)
    assert Simulation(p).state == s


def test_derivative_by_name_is_the_model():
    """Level vehicle, rotors at W: position rate = velocity, vertical acceleration 4 b W^2 / m - g,
    no angular acceleration (equal rotors), each rotor rate Bm V - Am2 W^2; attitude rate from the body rates."""
    p = Params().replace("ground", enabled=False)
    a, layout = p.airframe, state_layout(p)
    w, v = 700.0, 2.0
    s = layout.pack(pos_enu_m=(1.0, 2.0, 3.0), vel_enu_mps=(0.5, -0.5, 0.25), attitude=(1.0, 0.0, 0.0, 0.0),
                    rates_radps_flu=(0.0, 0.0, 0.2), rotor_radps=(w,) * 4)
    ds = make_derivative(p)(s, (a.motor_bm_radps2_per_v * v,) * 4, (0.0, 0.0, 0.0))
    d = {name: ds[layout.slices[name]] for name in layout.names}
    assert d["pos_enu_m"] == (0.5, -0.5, 0.25)
    assert d["vel_enu_mps"] == pytest.approx((0.0, 0.0, 4 * a.thrust_coeff_b * w * w / a.mass_kg - a.gravity_mps2),
                                             abs=1e-12)
    assert d["attitude"] == pytest.approx((0.0, 0.0, 0.0, 0.1), abs=1e-15)  # qdot = 1/2 q (0, 0, 0, r)
    assert d["rates_radps_flu"] == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert d["rotor_radps"] == pytest.approx((a.motor_bm_radps2_per_v * v - a.motor_am2_per_rad * w * w,) * 4,
                                             rel=1e-12)


@pytest.mark.parametrize("attitude", ["quaternion", "euler"])
def test_batch_member_from_a_packed_state_equals_its_single_run(attitude):
    """A batch whose members start from different states built by name, each with its own voltages,
    equals the single runs from the same states, bit for bit."""
    p = _params("x", attitude).replace("wind", enabled=True)
    layout, vh, w_h = state_layout(p), hover_voltage_v(p.airframe), hover_rotor_speed_radps(p.airframe)
    n = 3
    att = ((1.0, 0.0, 0.0, 0.0), frames.euler_to_quat(0.1, -0.1, 0.5), frames.euler_to_quat(-0.2, 0.1, -1.0))
    if attitude == "euler":
        att = tuple(frames.quat_to_euler(q) for q in att)
    members = [layout.pack(pos_enu_m=(0.0, j, 2.0 + j), vel_enu_mps=(0.1 * j, 0.0, -0.1), attitude=att[j],
                           rates_radps_flu=(0.1 * j, -0.2, 0.3), rotor_radps=(w_h + 10.0 * j, w_h, w_h - 5.0, w_h))
               for j in range(n)]
    batch = Simulation(p, n=n, seeds=[p.wind.seed] * n)
    batch.set_state(tuple(np.array(entries) for entries in zip(*members)))

    def volts(k, j):
        return tuple(vh * (1.0 + 0.02 * math.sin(0.1 * k + i + j)) for i in range(4))

    for k in range(200):
        batch.step(tuple(np.array(v) for v in zip(*(volts(k, j) for j in range(n)))))
    for j in range(n):
        single = Simulation(p)
        single.set_state(members[j])
        for k in range(200):
            single.step(volts(k, j))
        assert tuple(float(c[j]) for c in batch.state) == single.state
        assert tuple(float(c[j]) for c in batch.rotor_radps) == single.rotor_radps


def test_quaternion_stays_unit_and_rotors_in_range_while_tumbling():
    """The constraint after each step: |q| = 1 to rounding and 0 <= W <= Wmax, under full and no voltage."""
    p = Params().replace("ground", enabled=False).replace(
        "initial", pos_enu_m=(0.0, 0.0, 100.0), rates_radps_flu=(3.0, -2.0, 1.0),
        rotor_radps=(1300.0, 0.0, 1300.0, 5.0))
    sim = Simulation(p)
    a = p.airframe
    for k in range(300):
        sim.step((a.vmax_v, 0.0, a.vmax_v * (k % 2), 0.0))
        assert abs(math.fsum(c * c for c in sim.quat_wxyz_enu_flu) - 1.0) < 1e-15
        assert all(0.0 <= w <= a.wmax_radps for w in sim.rotor_radps)
    assert min(sim.rotor_radps) == 0.0 and max(sim.rotor_radps) == a.wmax_radps


def test_vehicles_kept_in_batch_rows_step_as_alone_in_any_grouping():
    """After Simulation.step_together each vehicle keeps its state as its row of the batch's arrays
    until read: batches of changing membership (members coming from several earlier batches and
    from steps alone), states read and set between them, give every vehicle the bits of its own
    single run, and its views (the specific force reads the state before the step) those too."""
    p = Params()
    h = hover_voltage_v(p.airframe)
    starts = [p.replace("initial", pos_enu_m=(0.3 * i, -0.2 * i, 1.0 + 0.1 * i), euler_rad=(0.02 * i, 0.0, 0.1 * i))
              for i in range(9)]
    batched, alone = [Simulation(q) for q in starts], [Simulation(q) for q in starts]
    rng = np.random.default_rng(7)
    for k in range(24):
        volts = [tuple(h + rng.normal(0.0, 0.3, 4)) for _ in starts]
        order = rng.permutation(len(starts)).tolist()
        cut = int(rng.integers(1, len(starts)))
        for group in (order[:cut], order[cut:]):
            if len(group) == 1:
                batched[group[0]].step(volts[group[0]])
            else:
                Simulation.step_together([batched[i] for i in group], [volts[i] for i in group])
        for s, v in zip(alone, volts):
            s.step(v)
        if k % 5 == 2:
            assert batched[k % 9].state == alone[k % 9].state                 # read between batches
        if k == 11:
            for s in (batched[4], alone[4]):
                s.set_state(tuple(x + 1e-3 for x in s.state))                 # set between batches
    for b, a in zip(batched, alone):
        assert (b.state, b.volts_v, b.k) == (a.state, a.volts_v, a.k)
        assert b.specific_force_flu == a.specific_force_flu
