"""The generated RK4 substep and battery status the simulation runs (vehicle/extended.py) against
the one statement of the model (vehicle.model.make_derivative under vehicle.integrator.rk4_step,
then vehicle.model.make_constraint; with the battery its terminal voltage and current held over
the substep, docs/model.md section 15): equal to float rounding, for floats and for batches, in
every combination of the models, the paper's alone included."""
import itertools

import numpy as np
import pytest

from vehicle import Params, hover_rotor_speed_radps
from vehicle.battery import soc_rate_per_a
from vehicle.extended import build
from vehicle.faults import RotorFaults
from vehicle.integrator import rk4_step
from vehicle.model import FLOAT, NUMPY, make_battery_status, make_constraint, make_derivative
from vehicle.state import initial_state, state_layout


def _params(attitude, air, drag, battery, ge, ground, frame="plus", r_int=0.012):
    p = Params().replace("integration", attitude=attitude).replace("ground", enabled=ground)
    p = p.replace("airframe", frame=frame)
    p = p.replace("air", model="air" if air else "force", speed_mps=4.0, profile="power")
    if drag:
        p = p.replace("drag", cda_x_m2=0.02, cda_y_m2=0.03, cda_z_m2=0.05, rotor_coeff=1e-5)
    p = p.replace("battery", enabled=battery, r_int_ohm=r_int).replace("ground_effect", enabled=ge)
    wh = hover_rotor_speed_radps(p.airframe)
    return p.replace("initial", pos_enu_m=(0.0, 0.0, 0.2), rotor_radps=(wh,) * p.airframe.rotor_count)


CASES = [c for c in itertools.product(("quaternion", "euler"), (False, True), (False, True), (False, True),
                                      (False, True), (False, True))]


def _random_states(p, rng, n):
    """n states near a hover with a tilt, rates, the ground touched for some (z < 0), and the
    battery at various charges (both ends included)."""
    layout = state_layout(p)
    base = np.array(initial_state(p), dtype=float)
    states = np.tile(base, (n, 1))
    states += rng.normal(0.0, 0.1, states.shape)
    sl = layout.slices
    states[:, sl["pos_enu_m"].start + 2] = rng.uniform(-0.02, 1.0, n)
    states[:, sl["vel_enu_mps"]] = rng.normal(0.0, 2.0, (n, 3))
    states[:, sl["rotor_radps"]] += rng.normal(0.0, 40.0, (n, layout.sizes["rotor_radps"]))
    if layout.attitude == "quaternion":
        q = states[:, sl["attitude"]]
        states[:, sl["attitude"]] = q / np.linalg.norm(q, axis=1, keepdims=True) * rng.uniform(0.999, 1.001, (n, 1))
    if "battery_soc" in sl:
        states[:, sl["battery_soc"].start] = np.r_[0.0, 1.0, -0.01, 1.01, rng.uniform(0.0, 1.0, n - 4)]
    return [tuple(row) for row in states.tolist()]


def _reference_substep(p, rotors=None):
    """RK4 of the reference derivative over one substep, then the constraint. With the battery its
    terminal voltage and current are held at their values at the substep's start (the reference
    status): the reference derivative of the vehicle without the battery, driven by
    Bm clamp(c_i V_terminal), and the charge soc + h dsoc/dt of that current. `rotors`: the rotor
    faults acting (vehicle.faults.RotorFaults)."""
    h = p.integration.dt_s / p.integration.substeps
    if not p.battery.enabled:
        f, constrain = make_derivative(p, FLOAT, rotors=rotors), make_constraint(p, FLOAT)
        return lambda s, command, ext: constrain(rk4_step(f, s, h, command, ext))
    q = p.replace("battery", enabled=False)
    f, constrain = make_derivative(q, FLOAT, rotors=rotors), make_constraint(q, FLOAT)
    status, a, rate = make_battery_status(p, FLOAT, rotors), p.airframe, soc_rate_per_a(p.battery)

    def substep(s, command, ext):
        vt, amps, soc = status(s)
        drive = tuple(a.motor_bm_radps2_per_v * min(max(c * vt, a.vmin_v), a.vmax_v) for c in command)
        return constrain(rk4_step(f, s[:-1], h, drive, ext)) + (soc + h * rate * amps,)
    return substep


def _substep(p, is_float, in_place=True, rotors=None):
    """The generated substep as substep(s, command, ext), with the battery given status(s)."""
    substep, status, _ = build(p, is_float, in_place, rotors)
    return (lambda s, command, ext: substep(s, command, ext, status(s))) if p.battery.enabled else substep


def _close(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.allclose(a, b, rtol=1e-12, atol=1e-12 * (1.0 + np.max(np.abs(b))))


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(
    str(x) if i == 0 else ("on" if x else "off") for i, x in enumerate(c)))
def test_generated_substep_equals_the_model(case):
    p = _params(*case)
    rng = np.random.default_rng(len(CASES) + CASES.index(case))
    states = _random_states(p, rng, 24)
    nr = p.airframe.rotor_count
    ref_substep, substep = _reference_substep(p), _substep(p, True)
    for s in states:
        command = tuple(rng.uniform(0.1, 0.3, nr)) if p.battery.enabled else tuple(rng.uniform(1500.0, 2500.0, nr))
        ext = tuple(rng.normal(0.0, 3.0, 3))
        assert _close(substep(s, command, ext), ref_substep(s, command, ext))
    # a batch of the same states: each member equals its float evaluation bit for bit
    cols = tuple(np.array(c) for c in zip(*states))
    command = tuple(np.full(len(states), 0.2 if p.battery.enabled else 2000.0) for _ in range(nr))
    ext = (np.linspace(-3.0, 3.0, len(states)), np.full(len(states), 1.0), np.zeros(len(states)))
    batch = _substep(p, False)(cols, command, ext)
    assert all((a == b).all() for a, b in zip(batch, _substep(p, False, in_place=False)(cols, command, ext)))
    assert _close(make_derivative(p, NUMPY)(cols, command, ext),
                  tuple(zip(*(make_derivative(p, FLOAT)(s, tuple(float(c[i]) for c in command),
                                                        tuple(float(x[i]) for x in ext)) for i, s in enumerate(states)))))
    for i, s in enumerate(states):
        single = substep(s, tuple(float(c[i]) for c in command), tuple(float(x[i]) for x in ext))
        assert single == tuple(float(c[i]) for c in batch)


@pytest.mark.parametrize("r_int", [0.0, 0.012, 5.0])
def test_generated_battery_status_equals_the_reference(r_int):
    p = _params("quaternion", True, True, True, True, True, r_int=r_int)
    rng = np.random.default_rng(3)
    ref, fast = make_battery_status(p, FLOAT), build(p, True)[1]
    for s in _random_states(p, rng, 30):
        assert _close(fast(s), ref(s))


@pytest.mark.parametrize("case", [c for c in CASES if c[0] == "quaternion"], ids=lambda c: "-".join(
    str(x) if i == 0 else ("on" if x else "off") for i, x in enumerate(c)))
def test_batch_with_scalar_command_and_air_equals_its_members_and_leaves_them(case):
    """The batch's command and air as plain floats and numpy scalars (as Simulation.step passes
    them): each member still equals its float run bit for bit, and the inputs are not written."""
    p = _params(*case)
    rng = np.random.default_rng(7)
    states = _random_states(p, rng, 12)
    cols = tuple(np.array(c) for c in zip(*states))
    kept = tuple(c.copy() for c in cols)
    command = tuple(np.float64(0.2 if p.battery.enabled else 2000.0) for _ in range(p.airframe.rotor_count))
    ext = (1.5, -0.5, 0.25)
    batch = _substep(p, False)(cols, command, ext)
    substep = _substep(p, True)
    for i, s in enumerate(states):
        assert substep(s, tuple(float(c) for c in command), ext) == tuple(float(c[i]) for c in batch)
    assert all((a == b).all() for a, b in zip(cols, kept))


ROTOR_FAULTS = [  # thrust 0.7 on one rotor; one off and one slow; one stuck and one propeller gone
    RotorFaults((1.0, 0.7, 1.0, 1.0), (1.0,) * 4, (1.0,) * 4, (1.0, 0.7, 1.0, 1.0)),
    RotorFaults((1.0,) * 4, (0.0, 1.0, 1.0 / 3.0, 1.0), (1.0, 1.0, 1.0 / 3.0, 1.0), (0.0, 1.0, 1.0, 1.0)),
    RotorFaults((1.0, 1.0, 0.0, 1.0), (1.0, 0.0, 1.0, 1.0), (1.0, 0.0, 1.0, 1.0), (1.0, 1.0, 0.0, 1.0)),
]


@pytest.mark.parametrize("case", [c for c in CASES if c[0] == "quaternion" and c[1] == c[2] == c[4]][:4],
                         ids=lambda c: "-".join(("on" if x else "off") for x in c[1:]))
@pytest.mark.parametrize("faults", range(len(ROTOR_FAULTS)))
def test_generated_substep_with_rotor_faults_equals_the_model(case, faults):
    """vehicle/faults.py's per-rotor factors, generated (vehicle/extended.py) and stated
    (vehicle/model.py): equal to float rounding; a batch member equal to its float run bit for bit,
    in both array forms."""
    p, rotors = _params(*case), ROTOR_FAULTS[faults]
    rng = np.random.default_rng(7 + faults)
    states = _random_states(p, rng, 12)
    ref_substep, substep = _reference_substep(p, rotors), _substep(p, True, rotors=rotors)
    command = (0.2,) * 4 if p.battery.enabled else (2000.0,) * 4
    ext = (0.5, -1.0, 0.2)
    for s in states:
        assert _close(substep(s, command, ext), ref_substep(s, command, ext))
    cols = tuple(np.array(c) for c in zip(*states))
    batch_command = tuple(np.full(len(states), c) for c in command)
    batch_ext = tuple(np.full(len(states), x) for x in ext)
    for in_place in (True, False):
        batch = _substep(p, False, in_place, rotors)(cols, batch_command, batch_ext)
        for i, s in enumerate(states):
            assert substep(s, command, ext) == tuple(float(c[i]) for c in batch)
