"""The closed-loop command line through a SITL it starts: a user's controller from a file flies,
a controller answering NaN stops the flight with one line naming the frame, usage errors exit 2."""
import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_scripts.__main__ import main
from support.processes import free_tcp_port

ROOT = Path(__file__).resolve().parent.parent


def _run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "gcs_scripts", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_a_users_controller_from_a_file_flies_the_line(tmp_path):
    r = _run("line", "--closed-loop", "--frames", "150", "--out", str(tmp_path),
             "--controller", str(ROOT / "docs" / "example_controller.py") + ":Hover")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "line_closed_loop_no_wind_metrics.json").read_text())
    assert m["frames"] == 150 and m["error"] is None and m["max_m"] < 0.05


def test_the_reference_controller_flies_the_line_closed_loop_with_wind(tmp_path):
    r = _run("line", "--closed-loop", "--wind", "--frames", "200", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "line_closed_loop_wind_metrics.json").read_text())
    assert m["rms_m"] < 1e-3 and m["clamped_frames"] == 0


def test_a_closed_loop_flight_with_zenoh_publishes_its_reference(tmp_path):
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"   # where the SITL the command starts listens
    meeting = f"tcp/127.0.0.1:{free_tcp_port()}"    # where this subscriber listens, as a view does
    config = zenoh.Config()
    for key, value in (("mode", "peer"), ("scouting/multicast/enabled", False), ("listen/endpoints", [meeting])):
        config.insert_json5(key, json.dumps(value))
    seen: dict[str, dict] = {}
    with zenoh.open(config) as session:
        subscriber = session.declare_subscriber(  # kept: zenoh drops a subscriber nobody holds
            "quadsitl/*/reference", lambda s: seen.setdefault(str(s.key_expr), json.loads(s.payload.to_string())))
        states = session.declare_subscriber(  # the first sample is the first frame's: nothing lost at start
            "quadsitl/*/state", lambda s: seen.setdefault("first state", json.loads(s.payload.to_string())))
        r = _run("circle", "--closed-loop", "--zenoh", "--zenoh-endpoint", endpoint, "--zenoh-connect", meeting,
                 "--frames", "200", "--out", str(tmp_path))
        subscriber.undeclare()
        states.undeclare()
    assert r.returncode == 0, r.stderr
    assert seen["first state"]["t_us"] == 0
    reference = seen["quadsitl/1/reference"]
    assert reference["scenario"] == "circle" and reference["points_enu_m"][0] == pytest.approx([0.8, 0.0, 1.2])


def test_a_controller_returning_nan_stops_with_one_line_and_keeps_the_log(tmp_path):
    (tmp_path / "bad.py").write_text(
        "class Bad:\n    def __init__(self, params): pass\n    def reset(self): pass\n"
        "    def update(self, t_s, state, reference):\n        return [2.1] * 4 if t_s < 0.05 else [float('nan')] * 4\n")
    r = _run("takeoff", "--out", str(tmp_path), "--controller", f"{tmp_path / 'bad.py'}:Bad")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1 and "non-finite voltage at frame 5 (t = 0.05 s)" in lines[0], r.stderr
    m = json.loads((tmp_path / "takeoff_closed_loop_no_wind_metrics.json").read_text())
    assert m["frames"] == 5 and "frame 5" in m["error"]
    assert len((tmp_path / "takeoff_closed_loop_no_wind.csv").read_text().splitlines()) == 1 + 6


@pytest.mark.parametrize("args, text", [
    (["takeoff", "--controller", "no_such_module:C"], "cannot import no_such_module"),
    (["takeoff", "--controller", "gcs_scripts.control.geometric:Nothing"], "has no class Nothing"),
    (["takeoff", "--controller", "nocolon"], "is not MODULE:CLASS"),
    (["line", "--controller-params", "missing.toml"], "cannot read"),
    (["line", "--controller", "gcs_scripts.control.geometric:GeometricController"], "need --closed-loop"),
])
def test_bad_controller_options_are_usage_errors(capsys, args, text):
    with pytest.raises(SystemExit) as e:
        main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and text in err[0], err


def test_montecarlo_closed_loop_flies_the_batch_with_the_reference_controller(tmp_path):
    r = _run("montecarlo", "line", "--closed-loop", "--seeds", "6", "--frames", "200", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("line, wind, closed loop, 6 seeds") and "clamped_frames" in r.stdout
    rms = next(line for line in r.stdout.splitlines() if line.strip().startswith("rms_m")).split()
    assert 0 < float(rms[-1]) < 2e-3  # p95 of the RMS, m
    assert (tmp_path / "line_closed_loop_montecarlo_rms.png").exists()


def test_montecarlo_controller_without_closed_loop_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["montecarlo", "line", "--controller", "gcs_scripts.control.geometric:GeometricController"])
    assert e.value.code == 2 and "need --closed-loop" in capsys.readouterr().err


def test_a_zenoh_endpoint_in_use_names_the_scenarios_options(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        r = _run("line", "--zenoh", "--zenoh-endpoint", f"tcp/127.0.0.1:{taken.getsockname()[1]}", "--frames", "1",
                 "--out", str(tmp_path))
    [line] = r.stderr.strip().splitlines()
    assert r.returncode == 1 and line.startswith("gcs_scripts: error: --zenoh-endpoint tcp/127.0.0.1:"), line
    assert "--instance" not in line and "--zenoh-listen" not in line and "--connect" in line


def _heavier(tmp_path) -> Path:
    vehicle = tmp_path / "my_vehicle.toml"
    vehicle.write_text("[airframe]\nmass_kg = 0.6\n")
    return vehicle


def test_closed_loop_flies_the_vehicle_a_running_sitl_holds(tmp_path):
    from support.sitl import running_sitl
    vehicle = _heavier(tmp_path)
    with running_sitl("--params", str(vehicle)) as sitl:
        for believed in ([], ["--controller-params", str(vehicle)]):
            r = _run("line", "--closed-loop", *believed, "--connect", f"udpout:127.0.0.1:{sitl.port}",
                     "--frames", "150", "--out", str(tmp_path))
            assert r.returncode == 0, r.stderr
            m = json.loads((tmp_path / "line_closed_loop_no_wind_metrics.json").read_text())
            assert m["error"] is None and m["max_m"] < 1e-3, m


def test_scenarios_starting_their_own_sitl_take_params(tmp_path):
    vehicle = _heavier(tmp_path)
    closed = _run("line", "--closed-loop", "--params", str(vehicle), "--frames", "150", "--out", str(tmp_path))
    assert closed.returncode == 0, closed.stderr
    assert json.loads((tmp_path / "line_closed_loop_no_wind_metrics.json").read_text())["max_m"] < 1e-3
    opened = _run("line", "--params", str(vehicle), "--frames", "150", "--out", str(tmp_path))
    assert opened.returncode == 0, opened.stderr   # the commands computed for that vehicle: exact
    assert json.loads((tmp_path / "line_no_wind_metrics.json").read_text())["max_m"] < 1e-5


def test_a_scenarios_own_sitl_on_the_default_network_has_a_vehicle_id_of_its_own():
    import argparse
    import os

    from gcs_scripts import zenoh_reference
    default = argparse.Namespace(connect=None, zenoh_endpoint=None, command="circle")
    assert zenoh_reference.vehicle_id(default, 1) == f"circle-{os.getpid()}"  # never vehicle 1 of a SITL running
    private = argparse.Namespace(connect=None, zenoh_endpoint="tcp/127.0.0.1:7600", command="circle")
    assert zenoh_reference.vehicle_id(private, 1) == "1"
    running = argparse.Namespace(connect="udpout:127.0.0.1:14560", zenoh_endpoint=None, command="line")
    assert zenoh_reference.vehicle_id(running, 7) == "7"
