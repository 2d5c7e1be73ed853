"""The command line, run as a user runs it (each command starts and stops its own SITL)."""
import json
import os
import signal
import socket
import subprocess
import sys

TIMEOUT_S = 120


def _run(*args):
    """Run the CLI in its own process group, so that a timeout kills it and the SITL it started."""
    p = subprocess.Popen([sys.executable, "-m", "gcs_scripts", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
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


def test_an_unknown_scenario_is_one_line_and_exit_2():
    _one_line_error(_run("hexagon"), 2, "invalid choice: 'hexagon'")


def test_no_sitl_answering_is_one_line_and_exit_1():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))  # bound, never answering
        _one_line_error(_run("line", "--connect", f"udp:127.0.0.1:{s.getsockname()[1]}"), 1, "no SITL answered")


def test_a_bad_connect_address_is_one_line_and_exit_1():
    _one_line_error(_run("roll", "--connect", "serial:/dev/ttyUSB0"), 1, "expected udp:HOST:PORT")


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


def test_connect_flies_through_a_running_sitl(tmp_path):
    from gcs_scripts.client import SitlProcess
    with SitlProcess() as sitl:
        r = _run("yaw", "--connect", sitl.address, "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("yaw pulse: psi rose to") and "as the model predicts" in r.stdout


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


def test_paper_writes_the_report_and_metrics_json(tmp_path):
    r = _run("paper", "--seeds", "20", "--frames", "160", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    for name in ("line", "circle"):
        assert m[name]["no_wind"]["rms_m"] <= 1e-6 and m[name]["wind"]["rms_m"] > 1e-3  # 1.6 s of wind: centimetres
        assert set(m[name]["wind"]) >= {"rms_m", "max_m", "final_m"}
    assert all(v["as_predicted"] for v in m["natural"].values())
    assert "pitch pulse: theta rose to" in r.stdout and "as the model predicts" in r.stdout
    report = (tmp_path / "report.md").read_text()
    assert "Table 7" in report and "Table 8" in report and "0.3041" in report and "![line_path3d](line_path3d.png)" in report
