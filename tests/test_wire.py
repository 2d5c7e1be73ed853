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
