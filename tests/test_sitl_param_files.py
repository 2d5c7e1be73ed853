"""Parameter files in ArduPilot/MAVProxy's NAME VALUE form (`--params FILE.parm`), the dumps to
TOML and .parm (`--dump-params`), and bad files: one line, exit 2, nothing changed."""
from __future__ import annotations

import subprocess
import sys

import pytest

from support.processes import ROOT
from vehicle import ParamError, Params, load_params
from wire import params as wire_params


def _run(*args: str):
    return subprocess.run([sys.executable, "-m", "sitl", "--no-zenoh", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=30)


def test_parm_form_of_mavproxy_and_mission_planner():
    text = ("# saved by MAVProxy\n"
            "SIM_MASS         0.600000\n"
            "SIM_VMIN,20   # above the old SIM_VMAX: the file's values are checked together\n"
            "sim_vmax 30\n"
            "\n"
            "INIT_Z 2.5\n"
            "INIT_X 1\n"
            "SIM_FRAME 1\n"
            "WIND_SEED 0x10\n"
            "INIT_Z 3\n")                 # given twice: the last one, as MAVProxy's param load
    p = wire_params.parse_parm(text, "f.parm")
    a = p.airframe
    assert (a.mass_kg, a.vmin_v, a.vmax_v, a.frame) == (0.6, 20.0, 30.0, "x")
    assert p.initial.pos_enu_m == (1.0, 0.0, 3.0) and p.wind.seed == 16
    assert p.airframe.ixx_kgm2 == Params().airframe.ixx_kgm2


@pytest.mark.parametrize("text, words", [
    ("SIM_MASS 0.5\nFRAME_CLASS 1\n", ["f.parm:2", "unknown parameter FRAME_CLASS"]),
    ("SIM_MASS 0.5 1\n", ["f.parm:1", "NAME VALUE"]),
    ("SIM_MASS\n", ["f.parm:1", "NAME VALUE"]),
    ("SIM_MASS heavy\n", ["f.parm:1", "SIM_MASS", "not a number"]),
    ("WIND_SEED 0xZZ\n", ["f.parm:1", "WIND_SEED", "not a number"]),
    ("WIND_SEED 0x" + "f" * 400 + "\n", ["f.parm:1", "WIND_SEED", "not a number"]),
    ("SIM_MASS 5000\n", ["f.parm:1", "SIM_MASS", "outside [0.001, 1000] kg"]),
    ("INIT_X 1e308\n", ["f.parm:1", "INIT_X", "outside"]),
    ("SIM_H 1e-9\n", ["f.parm:1", "SIM_H", "outside"]),
    ("SIM_DT 1e6\n", ["f.parm:1", "SIM_DT", "outside"]),
    ("SIM_DT 1\nSIM_H 1e-5\n", ["f.parm", "substeps", "at most 1000"]),
    ("SIM_MASS inf\n", ["SIM_MASS", "finite"]),
    ("SIM_FRAME 0.5\n", ["SIM_FRAME", "integer"]),
    ("SIM_VMIN 20\n", ["f.parm", "vmin_v", "vmax_v"]),
])
def test_parm_refusals_name_the_line(text, words):
    with pytest.raises(ParamError) as err:
        wire_params.parse_parm(text, "f.parm")
    assert all(w in str(err.value) for w in words) and "\n" not in str(err.value), str(err.value)


@pytest.mark.parametrize("suffix", [".parm", ".toml"])
def test_dump_reads_back_to_the_parameters_it_was_given(tmp_path, suffix):
    given = tmp_path / "given.parm"
    given.write_text("SIM_MASS 0.5123\nSIM_FRAME 1\nINIT_Z 4.25\nBAT_ENABLE 1\nBAT_CELLS 6\n")
    out = tmp_path / f"dump{suffix}"
    r = _run("--params", str(given), "--param", "WIND_TAU=0.9", "--dump-params", str(out))
    assert r.returncode == 0 and r.stderr == "", r.stderr
    want = wire_params.with_value(wire_params.load_file(given), "WIND_TAU", 0.9)
    assert wire_params.load_file(out) == want
    assert want.airframe.mass_kg == 0.5123 and want.battery.cells == 6 and want.initial.pos_enu_m[2] == 4.25


def test_dump_to_stdout_is_toml_of_the_defaults(tmp_path):
    r = _run("--dump-params", "-")
    assert r.returncode == 0
    path = tmp_path / "p.toml"
    path.write_text(r.stdout)
    assert load_params(path) == Params()


@pytest.mark.parametrize("name, content, needle", [
    ("bin.parm", bytes(range(256)), "not UTF-8"),
    ("u16.toml", "[airframe]\nmass_kg = 0.5\n".encode("utf-16"), "not UTF-8"),
    ("u16.parm", "SIM_MASS 0.5\n".encode("utf-16"), "not UTF-8"),
    ("deep.toml", ("a = " + "[" * 100_000 + "]" * 100_000).encode(), "nested too deeply"),
    ("deep.toml", ("[airframe]\nmass_kg = " + "{a=" * 100_000 + "}" * 100_000).encode(), "nested too deeply"),
    ("key.toml", b"[airframe]\nmass = 1\n", "unknown key airframe.mass"),
    ("type.toml", b"[ground]\nenabled = 1\n", "true or false"),
    ("big.toml", b"[integration]\ndt_s = 1e6\n", "integration.dt_s"),
    ("frame.parm", b"SIM_DT 1\nSIM_H 1e-5\n", "substeps"),
])
def test_bad_files_exit_2_with_one_line(tmp_path, name, content, needle):
    path = tmp_path / name
    path.write_bytes(content)
    out = tmp_path / "never.toml"
    r = _run("--params", str(path), "--dump-params", str(out))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("quadsitl: error:"), r.stderr
    assert needle in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()


def test_param_assignments_refused_together():
    r = _run("--param", "SIM_DT=1", "--param", "SIM_H=1e-5", "--dump-params", "-")
    assert r.returncode == 2 and "substeps" in r.stderr and r.stdout == ""
