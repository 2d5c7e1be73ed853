"""The wire contract: one volts mapping for a message and for arrays, the parameter table's limits."""
import numpy as np

from vehicle import Airframe
from wire import params as wire_params
from wire.controls import volts_from_controls


def test_one_message_and_an_array_map_controls_to_the_same_volts():
    a = Airframe(vmin_v=0.7, vmax_v=12.3)
    rng = np.random.default_rng(3)
    controls = np.concatenate([rng.uniform(-0.2, 1.2, (50, 4)), [[0.0, 1.0, -1.0, 2.0]]]).astype(np.float32)
    batch = volts_from_controls(controls, a)
    for row, want in zip(controls, batch):
        one = volts_from_controls([float(c) for c in row] + [float("nan")] * 12, a)  # controls[4..] ignored
        assert one == tuple(want)
    assert tuple(batch[-1]) == (0.7, 12.3, 0.7, 12.3)
    assert volts_from_controls(controls[0, 1], a) == batch[0, 1]   # a numpy scalar is one control


def test_parameter_names_fit_mavlink_param_id():
    assert all(len(s.name) <= wire_params.PARAM_ID_LEN for s in wire_params.TABLE)
    assert len(set(wire_params.BY_NAME)) == len(wire_params.TABLE)


def _bundle_of(sim):
    from sitl.bundle import VehicleState, state_bundle
    from sitl.geo import Home
    home = Home()
    return state_bundle(VehicleState(sim, home, home.projection))


def test_the_bundle_decodes_to_the_state_the_sitl_encoded():
    """sitl.bundle encodes, wire.bundle decodes: the state comes back in ENU/FLU as float32 of it."""
    from pymavlink.dialects.v20 import common as mavlink2
    from vehicle import Params, Simulation
    from wire import bundle as wire_bundle

    sim = Simulation(Params())
    for _ in range(30):
        sim.step((9.0, 8.0, 9.5, 8.5))
    mav = mavlink2.MAVLink(None)
    msgs = [mav.parse_char(m.pack(mav)) for m in _bundle_of(sim)]        # through the wire's float32
    assert tuple(m.get_type() for m in msgs) == wire_bundle.MESSAGES
    b = wire_bundle.decode({m.get_type(): m for m in msgs[:3]}, msgs[3])
    f32 = lambda v: tuple(float(np.float32(x)) for x in v)
    assert b.t_us == sim.t_us
    assert b.volts_v == f32(sim.volts_v) and b.rotor_radps == f32(sim.rotor_radps)
    np.testing.assert_allclose(b.pos_enu_m, sim.pos_enu_m, rtol=1e-6)
    np.testing.assert_allclose(b.quat_wxyz_enu_flu, sim.quat_wxyz_enu_flu, atol=1e-7)
    np.testing.assert_allclose(b.accel_flu_mps2, sim.specific_force_flu, atol=wire_bundle.MG_MPS2)
    late = mavlink2.MAVLink_hil_state_quaternion_message(sim.t_us + 1000, *[0] * 15)
    assert wire_bundle.decode({m.get_type(): m for m in msgs[:3]}, late) is None   # parts of another time
    assert wire_bundle.decode({m.get_type(): m for m in msgs[:2]}, msgs[3]) is None


def test_the_actuator_layout_carries_its_rotor_count():
    """volts in [0:n], speeds in [n:2n], n from the active bitmask: 4 rotors as before (0xFF), 6 or 16 too."""
    from pymavlink.dialects.v20 import common as mavlink2
    from wire import bundle as wire_bundle

    for n in (4, 6, 16):
        volts, speeds = tuple(float(i) for i in range(n)), tuple(100.0 + i for i in range(n))
        active, values = wire_bundle.actuator_outputs(volts, speeds)
        assert len(values) == wire_bundle.ACTUATOR_SLOTS and wire_bundle.rotor_count(active) == n
        aos = mavlink2.MAVLink_actuator_output_status_message(0, active, values)
        assert wire_bundle.split_actuators(aos) == (volts, speeds)
    assert wire_bundle.actuator_outputs((1.0,) * 4, (2.0,) * 4)[0] == 0xFF


def test_one_message_clamps_as_min_max_would_bit_for_bit():
    a = Airframe(vmin_v=0.7, vmax_v=12.3)
    specials = [float("nan"), float("inf"), -float("inf"), -0.0, 0.0, 1.0, 1.0 + 1e-16, 5e-324, 1 - 1e-16, -1e-300]
    controls = specials + list(np.random.default_rng(4).uniform(-0.5, 1.5, 200))
    for c in controls:
        want = a.vmin_v + min(1.0, max(0.0, float(c))) * (a.vmax_v - a.vmin_v)
        assert volts_from_controls([c] * 4, a)[0].hex() == want.hex()
