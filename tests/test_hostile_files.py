"""Bad input files (issue 24 #11, the mission and tlog parts): one line naming the problem, exit
status 2, never a traceback nor a silently wrong mission; a mission file is checked before any
connection. (Parameter files: tests of vehicle/params.)"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts.__main__ import main
from gcs_scripts.autopilot import paths, plan_files
from gcs_scripts.identify import log
from sitl.bundle import VehicleState, state_bundle
from sitl.geo import Home
from sitl.tlog import Tlog
from support.processes import ROOT
from vehicle import Params, Simulation

HOME = (47.397742, 8.545594, 488.0)


def _plan(tmp_path, name: str, change) -> str:
    """A good .plan of the line, changed by change(plan dict); the text (INF becomes Infinity)."""
    plan_files.write_plan(tmp_path / "good.plan", HOME, paths.mission_items("line", HOME))
    plan = json.loads((tmp_path / "good.plan").read_text())
    change(plan)
    path = tmp_path / name
    path.write_text(json.dumps(plan).replace('"INF"', "Infinity"))
    return path


def _item(n: int):
    return lambda plan: plan["mission"]["items"][n]


BAD_PLANS = {
    "command Infinity": (lambda p: _item(0)(p).__setitem__("command", "INF"), "Infinity is not JSON"),
    "items a string": (lambda p: p["mission"].__setitem__("items", "abc"), "'items' must be a JSON list"),
    "command 70000": (lambda p: _item(0)(p).__setitem__("command", 70000), "command: 70000 is not an integer"),
    "latitude 1000": (lambda p: _item(1)(p)["params"].__setitem__(4, 1000.0), "latitude 1000.0"),
    "y True, 5 params": (lambda p: _item(1)(p).__setitem__("params", _item(1)(p)["params"][:4] + [True]),
                         "params must hold 7 values"),
    "y True": (lambda p: _item(1)(p)["params"].__setitem__(5, True), "True is not a finite number"),
    "home a string": (lambda p: p["mission"]["plannedHomePosition"].__setitem__(0, "47"), "not a finite number"),
    "frame -1": (lambda p: _item(1)(p).__setitem__("frame", -1), "frame: -1 is not an integer"),
}


@pytest.mark.parametrize("case", sorted(BAD_PLANS))
def test_bad_plan_files_are_one_named_error(tmp_path, case):
    change, message = BAD_PLANS[case]
    path = _plan(tmp_path, "bad.plan", change)
    with pytest.raises(ValueError, match=message):
        plan_files.read(path)


def test_deep_binary_and_utf16_mission_files_are_one_named_error(tmp_path):
    cases = {"deep.plan": ("[" * 100_000 + "]" * 100_000).encode(), "binary.plan": bytes(range(256)),
             "utf16.plan": json.dumps({"mission": {}}).encode("utf-16"),
             "inf.waypoints": b"QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\tinf\t8.5\t488\t1\n",
             "cmd.waypoints": b"QGC WPL 110\n0\t1\t0\t70000\t0\t0\t0\t0\t47\t8.5\t488\t1\n"}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ValueError) as e:
            plan_files.read(tmp_path / name)
        assert str(e.value).startswith(str(tmp_path / name)) and "\n" not in str(e.value), e.value


def test_a_bad_mission_file_exits_2_before_any_connection(tmp_path):
    path = _plan(tmp_path, "bad.plan", BAD_PLANS["command 70000"][0])
    start = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "gcs_scripts", "mission", str(path), "--autopilot", "udp:127.0.0.1:9"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "command: 70000" in lines[0] and "autopilot:" not in r.stderr, r.stderr
    assert time.monotonic() - start < 30    # no wait for an autopilot


def _fit(path) -> int:
    return main(["identify", "fit", str(path), "--mass", "0.5", "--arm-length", "0.2", "--out",
                 str(path) + ".toml"])


def _bundles_log(path, frames: int = 20, spoil=None):
    """A tlog of `frames` bundles of the paper's vehicle (spoil(k, bundle) may change them)."""
    sim, home, veh = Simulation(Params()), Home(), mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    tlog = Tlog(str(path))
    for k in range(frames):
        sim.step((6.0,) * 4)
        msgs = state_bundle(VehicleState(sim, home, home.projection))
        if spoil:
            spoil(k, msgs)
        for m in msgs:
            tlog.write(m.pack(veh))
    tlog.close()
    return path


def test_identify_fit_on_bad_logs_is_one_line_and_exit_2(tmp_path, capsys):
    good = _bundles_log(tmp_path / "good.tlog").read_bytes()
    (tmp_path / "cut.tlog").write_bytes(good[:700])             # cut inside its first kilobyte
    for value in (math.nan, math.inf):
        def spoil(k, msgs, value=value):
            if k == 7:
                msgs[2].actuator[0] = value
        _bundles_log(tmp_path / f"{value}.tlog", spoil=spoil)
    for path in ("/dev/null", tmp_path / "missing.tlog", tmp_path, tmp_path / "nan.tlog", tmp_path / "inf.tlog"):
        capsys.readouterr()
        assert _fit(path) == 2, path
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("gcs_scripts: error:"), err
    capsys.readouterr()
    assert _fit(tmp_path / "cut.tlog") in (1, 2)                # the few bundles left: refused, no traceback
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    with pytest.raises(log.LogError, match="non-finite values"):
        log.read(str(tmp_path / "nan.tlog"))
