"""Campaign specs: what they expand to, and every refusal as one line and exit 2 before any flight."""
import socket
import textwrap

import numpy as np
import pytest

from gcs_scripts.__main__ import main
from gcs_scripts.campaign import grid
from gcs_scripts.campaign.spec import SpecError, load_spec

GOOD = """
[scenario]
name = "line"
frames = 50
[params]
WIND_ENABLE = 1
[[axis]]
name = "SIM_MASS"
values = [0.45, 0.5]
[[axis]]
name = "wind_sigma"
range = { start = 0.0, stop = 0.1, num = 3 }
[[axis]]
name = "INIT_X"
draw = { dist = "normal", mean = 0.0, std = 0.05, n = 4, seed = 7 }
[seeds]
per_cell = 3
entropy = 11
"""


def _write(tmp_path, text: str, name: str = "spec.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_a_spec_expands_to_its_cells_and_seeds(tmp_path):
    spec = load_spec(_write(tmp_path, GOOD))
    assert [a.name for a in spec.axes] == ["SIM_MASS", "WIND_SIGMA", "INIT_X"]
    assert spec.axes[1].values == (0.0, 0.05, 0.1)                      # both ends included
    draws = spec.axes[2].values
    assert len(draws) == 4 and list(draws) == sorted(draws)
    assert draws == load_spec(_write(tmp_path, GOOD, "again.toml")).axes[2].values   # the draw's seed decides
    assert (spec.n_cells, spec.n_flights) == (24, 72)
    assert grid.cell_values(spec, 0) == (0.45, 0.0, draws[0])
    assert grid.cell_values(spec, 23) == (0.5, 0.1, draws[3])          # the last axis varies fastest
    assert grid.cell_values(spec, 4) == (0.45, 0.05, draws[0])
    seeds = grid.flight_seeds(spec, np.arange(spec.n_flights))
    assert np.all((seeds >= 0) & (seeds < 2 ** 24)) and len(set(seeds.tolist())) == spec.n_flights
    assert np.array_equal(grid.flight_seeds(spec, np.arange(30, 40)), seeds[30:40])   # by flight, not by batch


def test_common_seeds_give_every_cell_the_same_winds(tmp_path):
    spec = load_spec(_write(tmp_path, GOOD + "common = true\n"))
    seeds = grid.flight_seeds(spec, np.arange(spec.n_flights)).reshape(spec.n_cells, spec.per_cell)
    assert np.all(seeds == seeds[0]) and len(set(seeds[0].tolist())) == spec.per_cell


BAD = [
    ("unknown parameter", GOOD.replace('"INIT_X"', '"SIM_MAS"'), "axis SIM_MAS: unknown parameter SIM_MAS"),
    ("outside the limits", GOOD.replace("stop = 0.1", "stop = 2000.0"),
     "axis WIND_SIGMA: 2000 outside the parameter's limits [0, 1000] N"),
    ("an empty list", GOOD.replace("[0.45, 0.5]", "[]"), "axis SIM_MASS is empty"),
    ("an empty range", GOOD.replace("num = 3", "num = 0"), "axis WIND_SIGMA is empty"),
    ("an empty draw", GOOD.replace("n = 4", "n = 0"), "axis INIT_X is empty"),
    ("a draw past the limits", GOOD.replace('"INIT_X"', '"SIM_KD"'), "axis SIM_KD: -"),
    ("an unknown distribution", GOOD.replace('"normal"', '"cauchy"'), "draw dist must be one of uniform, normal"),
    ("the seeds as an axis", GOOD.replace('"INIT_X"', '"WIND_SEED"'), "not swept: the wind seeds are the campaign's"),
    ("an axis twice", GOOD.replace('"INIT_X"', '"SIM_MASS"'), "axis SIM_MASS is given twice"),
    ("an unknown key", GOOD.replace("per_cell", "per_cel"), "unknown key seeds.per_cel"),
    ("an unknown scenario", GOOD.replace('"line"', '"spiral"'), "scenario.name must be one of line, circle"),
    ("open-loop take-off", GOOD.replace('"line"', '"takeoff"'), "flies closed loop only"),
    ("a controller that is not there", GOOD.replace("frames = 50", 'frames = 50\nloop = "closed"')
     + '[controller]\nclass = "no.such.module:Ctl"\n', "controller.class: 'no.such.module:Ctl': cannot import"),
    ("an unknown metric", GOOD + '[metrics]\nnames = ["rms_m", "jerk"]\n', "unknown metric 'jerk'"),
    ("a cell the vehicle refuses", GOOD.replace('"INIT_X"', '"WIND_GUST_T0"').replace(
        'draw = { dist = "normal", mean = 0.0, std = 0.05, n = 4, seed = 7 }', "values = [5.0, 12.0]"),
     "cell 1 (SIM_MASS=0.45, WIND_SIGMA=0, WIND_GUST_T0=12): WIND_GUST_T0: wind.gust_t0_s (12.0) must be <"),
    ("not TOML", "[scenario\n", "not valid TOML"),
]


@pytest.mark.parametrize("text, message", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_spec_is_one_line_and_exit_2_before_any_flight(tmp_path, capsys, text, message):
    spec = _write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"gcs_scripts: error: {spec}") and message in err[0], err
    assert not out.exists()


def test_the_parser_names_the_file_and_the_part(tmp_path):
    with pytest.raises(SpecError, match=r"spec.toml: axis SIM_MASS needs exactly one of values, range, draw"):
        load_spec(_write(tmp_path, GOOD.replace("values = [0.45, 0.5]", "values = [0.45]\nrange = {}")))


def test_a_scheduler_that_does_not_answer_is_exit_2(tmp_path, capsys):
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["campaign", str(_write(tmp_path, GOOD)), "--out", str(tmp_path / "out"),
                 "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"the Dask scheduler tcp://127.0.0.1:{port} does not answer within 5 s" in err[0], err
    assert not (tmp_path / "out").exists()
