"""The command line, run as a user runs it (each command starts and stops its own SITL, or flies
one the test started)."""
import json
import re
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from gcs_scripts.__main__ import main
from support.sitl import Client, running_sitl

TIMEOUT_S = 120


def _start(*args) -> subprocess.Popen:
    """The CLI in its own process group, so that a timeout kills it and the SITL it started."""
    return subprocess.Popen([sys.executable, "-m", "gcs_scripts", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _run(*args, proc: subprocess.Popen | None = None):
    """Run the CLI (or wait for the one started) to its end."""
    p = proc or _start(*args)
    try:
        out, err = p.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def _one_line_error(r, rc: int, text: str):
    assert r.returncode == rc
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcs_scripts: error:") and text in lines[0], r.stderr


def _usage_error(capsys, args, text: str):
    """main() (in this process: parsing needs no SITL) refuses args with exit 2 and one line."""
    with pytest.raises(SystemExit) as e:
        main(list(args))
    _one_line_error(subprocess.CompletedProcess(args, e.value.code, "", capsys.readouterr().err), 2, text)


def test_an_unknown_scenario_is_one_line_and_exit_2():
    _one_line_error(_run("hexagon"), 2, "invalid choice: 'hexagon'")


def test_no_sitl_answering_is_one_line_and_exit_1():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))  # bound, never answering
        address = f"udp:127.0.0.1:{s.getsockname()[1]}"
        _one_line_error(_run("line", "--connect", address), 1, f"no answer at all from {address} to HEARTBEAT within 3 s")


@pytest.mark.parametrize("address, reason", [
    ("serial:/dev/ttyUSB0", "expected udpout:HOST:PORT or udp:HOST:PORT"),
    ("udp:127.0.0.1", "expected udpout:HOST:PORT"),
    ("udpin:0.0.0.0:14550", "udpin: would wait for the SITL to speak first")])
def test_a_bad_connect_address_is_a_usage_error(capsys, address, reason):
    _usage_error(capsys, ("roll", "--connect", address), f"argument --connect: bad address {address!r}: {reason}")


@pytest.mark.parametrize("args, text", [
    (("line", "--frames", "0"), "argument --frames: must be at least 1, got 0"),
    (("line", "--frames", "-5"), "argument --frames: must be at least 1, got -5"),
    (("demo", "--frames", "ten"), "argument --frames: 'ten' is not an integer"),
    (("montecarlo", "line", "--seeds", "0"), "argument --seeds: must be at least 1, got 0"),
    (("paper", "--seeds", "2.5"), "argument --seeds: '2.5' is not an integer"),
    (("circle", "--seed", "-1"), "argument --seed: must be in 0..16777216, got -1"),
    (("yaw", "--sysid", "256"), "argument --sysid: must be in 1..255, got 256"),
    (("roll", "--wind"), "--wind: the roll verdict compares the flight with the model's prediction without wind"),
    (("line", "--keep-params"), "--keep-params needs --connect"),
    (("hover", "--seconds", "0"), "argument --seconds: must be in (0, 3600], got 0"),
    (("hover", "--wind-speed", "nan"), "argument --wind-speed: must be in [0, 100], got nan"),
    (("physics", "--seed", "-1"), "argument --seed: must be in 0..16777216, got -1"),
    (("endurance", "--capacity", "0"), "argument --capacity: must be in [1, 1e+06], got 0"),
    (("identify", "fit", "x.tlog", "--mass", "1", "--arm-length", "0.2", "--out", "p.toml", "--substeps", "0"),
     "argument --substeps: must be in 1..1000, got 0")])
def test_bad_options_are_usage_errors_naming_the_option(capsys, args, text):
    _usage_error(capsys, args, text)


def test_help_lists_every_command_and_every_option_has_a_help_text(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    listed = capsys.readouterr().out
    for command in ("hover", "endurance", "physics", "identify", "mission", "offboard", "takeoff", "demo"):
        assert re.search(rf"^    {command}\b", listed, re.M), command
    for command in (["hover"], ["endurance"], ["physics"], ["identify", "fly"], ["identify", "fit"],
                    ["identify", "replay"]):
        with pytest.raises(SystemExit):
            main([*command, "--help"])
        lines = capsys.readouterr().out.split("options:\n")[1].splitlines()
        for i, line in enumerate(lines):  # names, then the help two spaces on or on the next line
            if line.startswith("  -"):
                below = lines[i + 1] if i + 1 < len(lines) else ""
                assert re.search(r"\S  +\S", line) or re.match(r" {8,}\S", below), (command, line)


def test_a_response_not_as_the_model_predicts_exits_1(tmp_path):
    r = _run("roll", "--frames", "40", "--out", str(tmp_path))  # stopped before the pulse at 0.5 s
    assert "NOT as the model predicts" in r.stdout
    _one_line_error(r, 1, "NOT as the model predicts: roll")


def test_a_scenario_writes_csv_metrics_and_figures(tmp_path):
    r = _run("line", "--wind", "--seed", "4", "--frames", "300", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "line (wind): RMS" in r.stdout
    m = json.loads((tmp_path / "line_wind_metrics.json").read_text())
    assert m["seed"] == 4 and m["frames"] == 300 and m["rms_m"] > 0
    rows = (tmp_path / "line_wind.csv").read_text().splitlines()
    assert rows[0].startswith("t_s,x_m,y_m,z_m") and len(rows) == 302
    for kind in ("path3d", "xyz", "attitude", "rotors", "volts", "wind"):
        assert (tmp_path / f"line_wind_{kind}.png").stat().st_size > 10_000


def _params(sitl, names, target: int) -> dict[str, float]:
    """PARAM_REQUEST_READ of each name from another peer."""
    c = Client(sitl.addr)
    try:
        out = {}
        for name in names:
            c.send(c.enc.param_request_read_encode(target, 1, name.encode(), -1))
            out[name] = c.wait("PARAM_VALUE", pred=lambda m: m.param_id == name).param_value
        return out
    finally:
        c.close()


SHARED = ("--sysid", "7", "--param", "INIT_Z=2.5", "--param", "WIND_ENABLE=1", "--param", "WIND_SEED=9")


def test_connect_flies_a_sitl_of_any_system_id_and_restores_its_parameters(tmp_path):
    with running_sitl(*SHARED) as sitl:
        before = _params(sitl, ("INIT_Z", "WIND_ENABLE", "WIND_SEED", "SIM_GROUND"), target=7)
        r = _run("line", "--frames", "100", "--connect", f"udpout:127.0.0.1:{sitl.port}", "--out", str(tmp_path))
        assert r.returncode == 0, r.stderr
        assert _params(sitl, before, target=7) == before
    assert r.stdout.startswith("line (no wind): RMS")
    assert "restored the parameters this run changed" in r.stderr
    assert "INIT_Z=2.5" in r.stderr and "WIND_ENABLE=1.0" in r.stderr and "WIND_SEED=9.0" in r.stderr


def test_keep_params_leaves_the_scenarios_values(tmp_path):
    with running_sitl(*SHARED) as sitl:
        r = _run("yaw", "--connect", f"udp:127.0.0.1:{sitl.port}", "--keep-params", "--out", str(tmp_path))
        assert r.returncode == 0, r.stderr
        after = _params(sitl, ("INIT_Z", "WIND_ENABLE", "WIND_SEED"), target=7)
    assert after == {"INIT_Z": 1.0, "WIND_ENABLE": 0.0, "WIND_SEED": 0.0}
    assert r.stdout.startswith("yaw pulse: psi rose to") and "as the model predicts" in r.stdout
    assert "kept the parameters this run changed" in r.stderr and "INIT_Z 2.5 -> 1.0" in r.stderr


def test_ctrl_c_restores_the_parameters_and_exits_130(tmp_path):
    with running_sitl(*SHARED) as sitl:
        p = _start("paper", "--seeds", "1", "--connect", f"udp:127.0.0.1:{sitl.port}", "--out", str(tmp_path))
        deadline = time.monotonic() + 30
        while _params(sitl, ("INIT_Z",), target=7)["INIT_Z"] == 2.5:  # flying once the scenario set it
            assert time.monotonic() < deadline and p.poll() is None
        sitl.proc.send_signal(signal.SIGSTOP)   # the run now waits for its next answer: Ctrl-C lands in a flight
        try:
            assert p.poll() is None, "the run ended before the SITL was paused"
            os.killpg(p.pid, signal.SIGINT)
        finally:
            sitl.proc.send_signal(signal.SIGCONT)   # its restore needs the SITL
        r = _run(proc=p)
        assert _params(sitl, ("INIT_Z", "WIND_ENABLE", "WIND_SEED"), target=7) == \
            {"INIT_Z": 2.5, "WIND_ENABLE": 1.0, "WIND_SEED": 9.0}
    assert r.returncode == 130, (r.stderr, r.stdout[-300:])
    assert "restored the parameters this run changed" in r.stderr and "gcs_scripts: interrupted" in r.stderr


def test_a_wrong_sysid_says_target_system_mismatch(tmp_path):
    with running_sitl("--sysid", "7") as sitl:
        r = _run("yaw", "--connect", f"udp:127.0.0.1:{sitl.port}", "--sysid", "3", "--out", str(tmp_path))
    _one_line_error(r, 1, "target system mismatch, we addressed system 3, the SITL is system 7")


def test_sysid_without_connect_starts_the_sitl_with_it(tmp_path):
    r = _run("yaw", "--sysid", "42", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "as the model predicts" in r.stdout


def test_demo_prints_the_error_table_and_the_plot_path(tmp_path):
    r = _run("demo", "--frames", "200", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "| no wind |" in r.stdout and "| wind |" in r.stdout
    plot = r.stdout.strip().splitlines()[-1].removeprefix("plot: ")
    assert plot.endswith(".png") and (tmp_path / "line_path3d.png").exists()


def test_montecarlo_prints_percentiles_and_the_papers_rank(tmp_path):
    r = _run("montecarlo", "circle", "--seeds", "20", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "20 seeds" in r.stdout and "p95" in r.stdout and "paper's rms_m 2.8950 lies above" in r.stdout
    assert (tmp_path / "circle_montecarlo_rms.png").exists()


CASES = {"nominal", "model +", "model -", "one frame of extra delay", "float32 state (the wire)"}


def test_paper_writes_the_report_and_metrics_json(tmp_path):
    r = _run("paper", "--seeds", "20", "--frames", "160", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    for name in ("line", "circle"):
        assert m[name]["no_wind"]["rms_m"] <= 1e-6 and m[name]["wind"]["rms_m"] > 1e-3  # 1.6 s of wind: centimetres
        assert set(m[name]["wind"]) >= {"rms_m", "max_m", "final_m"}
        closed = m[name]["closed_loop"]
        for key in ("rms_m", "max_m", "final_m"):  # with wind the closed loop beats the open loop tenfold
            assert closed["wind"][key] < m[name]["wind"][key] / 10 and closed["no_wind"][key] < 1e-3
        assert closed["wind"]["error"] is None and closed["wind"]["clamped_frames"] == 0
        mc = m["montecarlo"][name]
        assert mc["closed_loop"]["n_seeds"] == 20 and set(mc["closed_loop"]["summary"]) >= {"rms_m", "max_tilt_deg"}
        assert mc["closed_loop"]["summary"]["rms_m"]["p95"] < mc["summary"]["rms_m"]["p5"] / 10
        assert set(m["robustness"]["worst"][name]) == CASES
        assert all(w["rms_m"] < 0.01 for w in m["robustness"]["worst"][name].values())
    assert m["robustness"]["n_seeds"] == 20
    assert all(v["as_predicted"] for v in m["natural"].values())
    assert "pitch pulse: theta rose to" in r.stdout and "as the model predicts" in r.stdout
    report = (tmp_path / "report.md").read_text()
    assert "Table 7" in report and "Table 8" in report and "0.3041" in report and "![line_path3d](line_path3d.png)" in report
    assert "| line (paper Table 7) | paper, open loop | ours, open loop | ours, closed loop |" in report
    assert "| wind: RMS [m] | 2.1879 |" in report and "closed loop, 20 seeds" in report
    assert "## Robustness of the closed loop" in report and "| model - |" in report
    for figure in ("line_xyz", "line_error", "circle_closed_loop_montecarlo_rms"):
        assert f"![{figure}]({figure}.png)" in report and (tmp_path / f"{figure}.png").stat().st_size > 10_000
