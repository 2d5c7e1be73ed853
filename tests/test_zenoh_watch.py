"""The watch tool: table rows, option checks, giving up without a SITL, and against a real SITL
with Zenoh on a free port (its --json and --get output in detail: test_zenoh_sitl)."""
import json
import math
import select
import subprocess
import sys
import time

import pytest

from sitl import watch
from support.processes import ROOT, free_tcp_port, stop_process

DEADLINE_S = 30.0


def test_table_row_shows_time_position_attitude_and_rotors():
    state = {"t_s": 1.25, "pos_enu_m": [1.0, -2.0, 3.5], "euler_rad_enu": [0.1, -0.2, math.pi / 2]}
    row = watch.table_row("7", {"state": state, "motors": {"rotor_radps": [620.6, 621.0, 619.9, 620.0]}})
    assert row.split() == ["7", "1.250", "1.00", "-2.00", "3.50", "5.7", "-11.5", "90.0", "621", "621", "620", "620"]
    assert watch.table_row("7", {"state": state}).split()[-1] == "-"
    assert "waiting" in watch.table_row("8", {"motors": {"rotor_radps": [0.0] * 4}})


def test_table_row_marks_a_stale_vehicle():
    state = {"t_s": 1.25, "pos_enu_m": [1.0, -2.0, 3.5], "euler_rad_enu": [0.1, -0.2, 0.0]}
    assert "stale" not in watch.table_row("7", {"state": state}, age_s=watch.STALE_S)
    assert watch.table_row("7", {"state": state}, age_s=12.4).split()[-2:] == ["stale", "12s"]
    assert watch.table_row("8", {}, age_s=3.0).endswith("(waiting for state)  stale 3s")


def test_get_only_for_queryable_topics(capsys):
    with pytest.raises(SystemExit) as done:
        watch.main(["--get", "--topic", "motors"])
    assert done.value.code == 2 and "--get answers" in capsys.readouterr().err


def test_bad_endpoint_is_exit_2(capsys):
    assert watch.main(["--zenoh-connect", "garbage"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("quadsitl.watch: error: ") and "garbage" in err


@pytest.mark.parametrize("argv, option", [
    (["--json", "--count", "0"], "--count"), (["--json", "--count", "-3"], "--count"),
    (["--refresh-hz", "0"], "--refresh-hz"), (["--refresh-hz", "-1"], "--refresh-hz"),
    (["--refresh-hz", "inf"], "--refresh-hz"), (["--get", "--timeout", "0"], "--timeout"),
    (["--get", "--timeout", "nan"], "--timeout"), (["--json", "--count", "1", "--timeout", "-1"], "--timeout"),
    (["--timeout", "5"], "--timeout"), (["--count", "5"], "--count"),
])
def test_counts_rates_and_timeouts_are_checked(argv, option, capsys):
    with pytest.raises(SystemExit) as done:
        watch.main(argv)
    err = capsys.readouterr().err
    assert done.value.code == 2 and option in err.splitlines()[-1], err


def test_get_without_a_sitl_says_so_and_exits_1(capsys):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    start = time.monotonic()
    assert watch.main(["--zenoh-connect", endpoint, "--get", "--timeout", "0.5"]) == 1
    assert time.monotonic() - start < 5
    out = capsys.readouterr()
    assert out.out == "" and out.err == f"quadsitl.watch: error: no vehicle answered on {endpoint} within 0.5 s\n"


def test_count_gives_up_after_the_timeout(capsys):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    start = time.monotonic()
    assert watch.main(["--zenoh-connect", endpoint, "--json", "--count", "2", "--timeout", "0.5"]) == 1
    assert 0.5 <= time.monotonic() - start < 5
    assert capsys.readouterr().err == (f"quadsitl.watch: error: 0 of 2 samples of quadsitl/*/state on {endpoint} "
                                       "within 0.5 s\n")


NORMAL = ("--zenoh-priority", "normal")
"""The SITLs' publishers at normal priority: these tests are about the watch tool, and must not wait
on a busy machine's spare CPU time (the default, idle, is tested in test_zenoh_sitl.py)."""


@pytest.fixture
def zenoh_sitl():
    """start(*options) -> the Zenoh endpoint of a SITL started with those options; all stopped after."""
    procs = []

    def start(*options: str) -> str:
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        proc = subprocess.Popen([sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", "--zenoh-listen",
                                 endpoint, *NORMAL, *options], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                text=True)
        procs.append(proc)
        assert select.select([proc.stdout], [], [], DEADLINE_S)[0] and "listening" in proc.stdout.readline()
        return endpoint
    yield start
    for proc in procs:
        stop_process(proc)
        proc.stdout.close()


def _watch(endpoint: str, *options: str, timeout_s: float = DEADLINE_S) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sitl.watch", "--zenoh-connect", endpoint, *options], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout_s)


def _table(endpoint: str, *options: str) -> subprocess.Popen:
    """`sitl.watch` printing its table, its stdout unbuffered: the tests select on the pipe, and a
    buffered readline would take the rows that came together and leave all but one unseen by the
    next select (a reader late on a busy machine)."""
    return subprocess.Popen([sys.executable, "-m", "sitl.watch", "--zenoh-connect", endpoint, *options], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, bufsize=0)


def test_get_and_count_against_a_sitl(zenoh_sitl):
    endpoint = zenoh_sitl("--realtime", "1")   # free-running: state samples flow by themselves
    got = _watch(endpoint, "--get", "--timeout", "10")
    assert got.returncode == 0 and json.loads(got.stdout)["vehicle_id"] == "1", got.stderr
    got = _watch(endpoint, "--json", "--count", "3", "--timeout", "20")
    times = [json.loads(line)["t_us"] for line in got.stdout.splitlines()]
    assert got.returncode == 0 and len(times) == 3 and times == sorted(times), got.stderr


def test_table_marks_an_idle_lockstep_vehicle_stale(zenoh_sitl):
    endpoint = zenoh_sitl()   # lock-step, nobody drives: no samples after the first
    proc = _table(endpoint, "--refresh-hz", "5")
    rows = []
    try:
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end and not any("stale" in r for r in rows):
            if select.select([proc.stdout], [], [], 1.0)[0]:
                rows.append(proc.stdout.readline().decode())
    finally:
        stop_process(proc)
        proc.stdout.close()
    vehicle_rows = [r for r in rows if r.startswith("1 ")]
    assert vehicle_rows and "stale" not in vehicle_rows[0] and "stale" in vehicle_rows[-1], rows[-5:]


def test_table_drops_a_vehicle_whose_sitl_stopped_and_says_none_answers():
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    sitl = subprocess.Popen([sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", "--zenoh-listen", endpoint,
                             *NORMAL],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    proc = _table(endpoint, "--refresh-hz", "5")

    def until(text: str) -> None:
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end:
            if select.select([proc.stdout], [], [], 1.0)[0] and proc.stdout.readline().decode().startswith(text):
                return
        raise AssertionError(f"no row starting {text!r}")
    try:
        assert "listening" in sitl.stdout.readline()
        until("1 ")
        stop_process(sitl)
        until(f"(no vehicle answers on {endpoint}")
    finally:
        stop_process(proc)
        stop_process(sitl)
        proc.stdout.close()
        sitl.stdout.close()


def test_fleet_news_marks_members_and_keeps_the_last_events():
    news = watch.FleetNews()
    news.take("state", {"fleet_id": "fleet0", "t_us": 10, "members": [
        {"vehicle_id": "1", "missed": 0, "frozen": False}, {"vehicle_id": "2", "missed": 7, "frozen": True}]}, 0.0)
    for n in range(watch.MAX_EVENTS + 2):
        news.take("events", {"fleet_id": "fleet0", "t_us": 1_500_000 + n, "kind": "collision", "text": f"hit {n}",
                             "vehicle_ids": ["1", "2"]}, 0.0)
    state = {"t_s": 1.25, "pos_enu_m": [1.0, -2.0, 3.5], "euler_rad_enu": [0.1, -0.2, 0.0]}
    assert watch.table_row("2", {"state": state}, member=news.members["2"]).split()[-4:] == ["fleet0", "missed", "7", "frozen"]
    assert watch.table_row("1", {"state": state}, member=news.members["1"]).split()[-3:] == ["fleet0", "missed", "0"]
    lines = news.lines()
    assert lines[0] == "fleet0: 2 members, 1 frozen, 7 missed ticks in all"
    assert len(lines) == 1 + watch.MAX_EVENTS and lines[-1].split() == ["1.500", "fleet0", "collision:", "hit", "6", "[1,", "2]"]
    news.take("state", {"fleet_id": "fleet0", "t_us": 20, "members": [{"vehicle_id": "1", "missed": 1, "frozen": False}]}, 1.0)
    assert set(news.members) == {"1"}   # 2 removed
    news.forget_gone(1.0 + watch.GONE_S + 0.1)
    assert news.members == {} and news.lines()[0].startswith("  ")


def test_table_shows_a_fleet_s_members_and_its_collisions():
    from sitl.zenoh_telemetry import ZenohFleetTelemetry
    from vehicle import Params, Simulation

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    fleet = ZenohFleetTelemetry([f"--zenoh-listen={endpoint}"], "test", 0, priority="normal")
    proc = _table(endpoint, "--zenoh-prefix", "test", "--refresh-hz", "20")
    sims = {vid: Simulation(Params()) for vid in ("1", "2")}
    members = {vid: fleet.member(vid, (0.0, 2.0 * n, 0.0)) for n, vid in enumerate(sims)}
    lines: list[str] = []
    try:
        end = time.monotonic() + DEADLINE_S
        tick = 0
        while not (any(line.startswith("2 ") and "fleet0 missed 3  frozen" in line for line in lines)
                   and any("fleet0 collision: 1 and 2 touch [1, 2]" in line for line in lines)):
            assert time.monotonic() < end, lines[-8:]
            for vid, member in members.items():
                member.frame(sims[vid])
            fleet.world(10_000 * tick, [("1", 0, False), ("2", 3, True)])
            if tick % 10 == 0:
                fleet.event("collision", "1 and 2 touch", ["1", "2"])
            tick += 1
            while select.select([proc.stdout], [], [], 0.05)[0]:
                lines.append(proc.stdout.readline().decode())
    finally:
        stop_process(proc)
        proc.stdout.close()
        fleet.close()
