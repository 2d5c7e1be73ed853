"""`python -m gcs_scripts mission|offboard` end to end against the fake autopilot (and its truth
port), the progress bar and the error metrics."""
from __future__ import annotations

import io
import json
import socket

import numpy as np
import pytest

from gcs_scripts.__main__ import main
from gcs_scripts.autopilot import commands, modes, paths, plan_files, truth
from support.autopilot import FakeAutopilot


def test_progress_bar():
    out = io.StringIO()
    bar = commands.Progress("upload", out, width=10)
    bar(1, 4)
    assert bar.line == "upload [##........] 1/4"
    bar(4, 4)
    bar(4, 4)  # a repeat writes nothing
    assert out.getvalue().endswith("\rupload [##########] 4/4\n")


def test_cross_track_and_summary():
    line = np.array([[0.0, 0.0, 1.0], [3.0, 0.0, 1.0]])
    e = truth.cross_track_m([[1.0, 0.3, 1.0], [4.0, 0.0, 1.0], [2.0, 0.0, 0.6]], line)
    assert e == pytest.approx([0.3, 1.0, 0.4])
    assert truth.summary([3.0, 4.0]) == pytest.approx({"rms_m": np.sqrt(12.5), "max_m": 4.0, "final_m": 4.0})


PAPER_OPEN_LOOP_RMS_M = {"line": 0.3041, "circle": 0.1591}


@pytest.mark.parametrize("autopilot,path", [(modes.ARDUPILOT, "line"), (modes.PX4, "circle")])
@pytest.mark.parametrize("kind", ["mission", "offboard"])
def test_the_paths_through_the_fake_autopilot(tmp_path, capsys, kind, autopilot, path):
    """The circle starts 0.8 m from home: the fake PX4 gets there only in OFFBOARD, which it
    grants only once setpoints stream."""
    with FakeAutopilot(autopilot=autopilot) as fake:
        rc = main([kind, path, "--autopilot", fake.address, "--truth", fake.truth_address,
                   "--out", str(tmp_path), "--timeout", "30"])
    err = capsys.readouterr().err
    assert rc == 0, err
    result = json.loads((tmp_path / f"{path}_{kind}_no_wind.json").read_text())
    assert result["autopilot"] == modes.NAMES[autopilot] and result["samples"] > 10
    assert result["cross_track"]["rms_m"] < 0.05
    if kind == "offboard":   # the fake flies on the wall clock (5x): a loaded machine's stalls lag it
        assert result["time_parametrised"]["max_m"] < 0.5
    else:  # the fake's clock runs 5x the wall clock, and the client is not what holds it back
        assert 2 * result["wall_s"] < result["autopilot_s"] < 8 * result["wall_s"]
    assert result["paper_open_loop"]["rms_m"] == PAPER_OPEN_LOOP_RMS_M[path]
    assert ("mission [" in err) == (kind == "mission")


def test_a_wpl_file_is_flown_without_truth(tmp_path, capsys):
    plan_files.write_wpl(tmp_path / "m.waypoints", FakeAutopilot.home, paths.mission_items("line", FakeAutopilot.home))
    with FakeAutopilot() as fake:
        assert main(["mission", str(tmp_path / "m.waypoints"), "--autopilot", fake.address, "--timeout", "20"]) == 0
        assert len(fake.mission) == 1 + len(paths.mission_items("line", FakeAutopilot.home))
    assert "landed and disarmed" in capsys.readouterr().err


def test_refusals_are_one_line(capsys):
    with FakeAutopilot(refuse_arm="PreArm: Throttle below failsafe") as fake:
        assert main(["offboard", "line", "--autopilot", fake.address, "--wind"]) == 1
        assert "--wind needs --truth" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="2"):
        main(["mission", "line", "--autopilot", "serial:x"])
    assert "bad autopilot address 'serial:x'" in capsys.readouterr().err


def test_an_item_reached_late_or_by_a_later_seq():
    events = {1: 1.0, 3: 2.0, 5: 3.0, 26: 4.0}  # ArduCopter: a waypoint before a DO command reports the DO's seq
    assert commands.reached_s(events, 2) == 2.0 and commands.reached_s(events, 26) == 4.0
    assert commands.reached_s(events, 27) == float("inf")


@pytest.mark.parametrize("kind", ["mission", "offboard"])
def test_no_autopilot_names_the_address_and_a_hint_and_timeout_bounds_the_heartbeat_wait(capsys, kind):
    with FakeAutopilot(silent=True) as fake:
        assert main([kind, "line", "--autopilot", fake.address, "--timeout", "0.3"]) == 1
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith(f"gcs_scripts: error: no HEARTBEAT from the autopilot at {fake.address} before the "
                           "run's bound of 0.3 s ran out; is the autopilot running"), line
    assert "udp:127.0.0.1:18570" in line and "tcp:127.0.0.1:5760" in line


def test_an_autopilot_port_refusing_tcp_is_one_line_naming_it(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))   # bound, not listening: connections are refused
        address = f"tcp:127.0.0.1:{s.getsockname()[1]}"
        assert main(["mission", "line", "--autopilot", address]) == 1
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith(f"gcs_scripts: error: cannot reach the autopilot at {address}: "), line
    assert "is the autopilot running" in line
