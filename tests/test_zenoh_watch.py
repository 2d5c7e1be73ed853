"""The watch tool's table rows and option checks (its --json and --get run in test_zenoh_sitl)."""
import math

import pytest

from sitl import watch


def test_table_row_shows_time_position_attitude_and_rotors():
    state = {"t_s": 1.25, "pos_enu_m": [1.0, -2.0, 3.5], "euler_rad_enu": [0.1, -0.2, math.pi / 2]}
    row = watch.table_row("7", {"state": state, "motors": {"rotor_radps": [620.6, 621.0, 619.9, 620.0]}})
    assert row.split() == ["7", "1.250", "1.00", "-2.00", "3.50", "5.7", "-11.5", "90.0", "621", "621", "620", "620"]
    assert watch.table_row("7", {"state": state}).split()[-1] == "-"
    assert "waiting" in watch.table_row("8", {"motors": {"rotor_radps": [0.0] * 4}})


def test_get_only_for_queryable_topics(capsys):
    with pytest.raises(SystemExit) as done:
        watch.main(["--get", "--topic", "motors"])
    assert done.value.code == 2 and "--get answers" in capsys.readouterr().err


def test_bad_endpoint_is_exit_2(capsys):
    with pytest.raises(SystemExit) as done:
        watch.main(["--zenoh-connect", "garbage"])
    assert done.value.code == 2 and "garbage" in capsys.readouterr().err
