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
