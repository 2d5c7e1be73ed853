"""The rotor count comes from the airframe: the wire, the controller interface and the histories
take n rotors (the vehicle lays out four today; six are checked where nothing else needs a mixer)."""
import numpy as np
import pytest

from gcs_scripts.control.interface import ControllerError, checked_volts
from gcs_scripts.flight import History
from vehicle import Airframe
from wire import params as wire_params
from wire.controls import padded, rotor_count, volts_from_controls


def test_the_wire_reads_one_control_per_rotor_of_the_frame():
    for frame in ("plus", "x"):
        a = Airframe(frame=frame)
        assert rotor_count(frame) == a.rotor_count == 4
        assert len(volts_from_controls(padded([0.5] * 4), a)) == a.rotor_count
    assert [s.name for s in wire_params.TABLE if s.name.startswith("INIT_W")] == \
        [f"INIT_W{i + 1}" for i in range(wire_params.MAX_ROTORS)]
    assert len(padded([1.0] * 6)) == 16


def test_the_controller_answer_is_checked_against_the_rotor_count():
    assert checked_volts((1.0,) * 6, 0, 0.0, None, 6) == (1.0,) * 6
    assert [v.shape for v in checked_volts([np.ones(3)] * 6, 0, 0.0, 3, 6)] == [(3,)] * 6
    with pytest.raises(ControllerError, match="expected 6 of shape"):
        checked_volts((1.0,) * 4, 0, 0.0, None, 6)


def test_a_history_has_one_speed_and_one_voltage_column_per_rotor():
    rows = [(k * 0.01, *range(12), *(100.0 + i for i in range(6)), *(5.0 + i for i in range(6))) for k in range(3)]
    h = History.from_rows(rows)
    assert h.rotor_radps.shape == h.volts_v.shape == (3, 6)
    assert h.columns[-12:] == (*(f"w{i}_radps" for i in range(1, 7)), *(f"v{i}_v" for i in range(1, 7)))
    assert h.table().shape == (3, len(h.columns)) and h.table()[0, -1] == 10.0
