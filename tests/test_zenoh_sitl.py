"""Zenoh telemetry of the real SITL process (`python -m sitl`), watched by `python -m sitl.watch`.

Every process is started here on free loopback ports (MAVLink UDP port 0, explicit Zenoh TCP
endpoints, no multicast), bounded in time, and killed at the end.
"""
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from support.driver import DEADLINE_S, DT_US, Driver, f32
from support.processes import Process, child_pids, free_tcp_port
from vehicle import frames

STEPS = 1000


def sitl(spawn, *zenoh_options: str) -> tuple[Process, Driver]:
    proc = spawn("-m", "sitl", "--listen", "udp:127.0.0.1:0", *zenoh_options)
    return proc, Driver(proc)


def watch(spawn, endpoints, *options: str) -> Process:
    connect = [arg for endpoint in endpoints for arg in ("--zenoh-connect", endpoint)]
    return spawn("-m", "sitl.watch", *connect, "--json", *options)


def synchronise(driver: Driver, watchers: list[Process], sysid: int = 1) -> None:
    """Resets until every watcher printed a sample of t_0: the subscribers are known to the SITL."""
    pending = list(watchers)
    deadline = time.monotonic() + DEADLINE_S
    while pending:
        assert time.monotonic() < deadline, "a watcher never saw the SITL"
        driver.reset(sysid)
        driver.bundle()
        for w in list(pending):
            try:
                w.line(timeout_s=0.3)
                pending.remove(w)
            except AssertionError:
                pass


def samples_until(w: Process, last_t_us: int) -> list[dict]:
    """A watcher's samples up to and including the one of last_t_us."""
    out = [json.loads(w.line())]
    while out[-1]["t_us"] != last_t_us:
        out.append(json.loads(w.line()))
    return out


def run_samples(samples: list[dict]) -> list[dict]:
    """The samples of one reset-and-run: the last t_0 sample (resets of the sync may still trail) on."""
    starts = [i for i, s in enumerate(samples) if s["t_us"] == 0]
    assert starts, "no sample of t_0"
    return samples[starts[-1]:]


def test_every_state_sample_of_a_lockstep_run_equals_its_bundle_and_get_answers(spawn):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    _, driver = sitl(spawn, "--zenoh-listen", endpoint, "--param", "SIM_MASS=0.5")
    states, motors = watch(spawn, [endpoint]), watch(spawn, [endpoint], "--topic", "motors")
    synchronise(driver, [states, motors])
    bundles = driver.run(STEPS)
    last = STEPS * DT_US
    state_run = run_samples(samples_until(states, last))
    motors_run = run_samples(samples_until(motors, last))
    assert [s["t_us"] for s in state_run] == [m["t_us"] for m in motors_run] == sorted(bundles)

    for s, m in zip(state_run, motors_run):
        b = bundles[s["t_us"]]
        lp, aq, hil, act = (b[t] for t in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "HIL_STATE_QUATERNION",
                                          "ACTUATOR_OUTPUT_STATUS"))
        assert [lp.x, lp.y, lp.z] == f32(s["pos_ned_m"])
        assert [lp.vx, lp.vy, lp.vz] == f32(s["vel_ned_mps"])
        assert [aq.q1, aq.q2, aq.q3, aq.q4] == list(hil.attitude_quaternion) == f32(s["quat_wxyz_ned_frd"])
        assert [aq.rollspeed, aq.pitchspeed, aq.yawspeed] == f32(frames.flu_to_frd(s["rates_radps_flu"]))
        assert lp.time_boot_ms == s["t_us"] // 1000 and act.time_usec == s["t_us"]
        assert list(act.actuator[:8]) == f32(m["volts_v"] + m["rotor_radps"])
        assert s["t_s"] == pytest.approx(s["t_us"] * 1e-6, abs=1e-12)

    reply = subprocess.run([sys.executable, "-m", "sitl.watch", "--zenoh-connect", endpoint, "--get"],
                           capture_output=True, text=True, timeout=DEADLINE_S)
    assert [json.loads(line) for line in reply.stdout.splitlines()] == [state_run[-1]]
    reply = subprocess.run([sys.executable, "-m", "sitl.watch", "--zenoh-connect", endpoint, "--get",
                            "--topic", "params"], capture_output=True, text=True, timeout=DEADLINE_S)
    params = json.loads(reply.stdout)
    assert params["vehicle_id"] == "1" and params["params"]["SIM_MASS"] == pytest.approx(0.5)
    assert len(params["params"]) >= 40


def test_one_wildcard_subscriber_sees_two_sitls(spawn):
    endpoints = [f"tcp/127.0.0.1:{free_tcp_port()}" for _ in range(2)]
    drivers = [sitl(spawn, "--sysid", str(n + 1), "--zenoh-listen", e)[1] for n, e in enumerate(endpoints)]
    watcher = watch(spawn, endpoints)
    for n, driver in enumerate(drivers):
        synchronise(driver, [watcher], sysid=n + 1)
    for n, driver in enumerate(drivers):
        driver.reset(n + 1)
        driver.bundle()
        for k in range(5):
            driver.step(k * DT_US, [0.2] * 4)
    seen: dict[str, int] = {}
    deadline = time.monotonic() + DEADLINE_S
    while seen != {"1": 5 * DT_US, "2": 5 * DT_US}:
        assert time.monotonic() < deadline, seen
        sample = json.loads(watcher.line())
        seen[sample["vehicle_id"]] = sample["t_us"]


def test_without_zenoh_the_sitl_is_unchanged(spawn):
    _, with_zenoh = sitl(spawn, "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}")
    _, without = sitl(spawn, "--no-zenoh")
    runs = [{t: {name: m.to_dict() for name, m in bundle.items()} for t, bundle in driver.run(100).items()}
            for driver in (with_zenoh, without)]
    assert runs[0] == runs[1]


def publisher_of(sitl_process: Process) -> int:
    """The pid of the SITL's Zenoh publisher process (its only child)."""
    children = child_pids(sitl_process.proc.pid)
    assert len(children) == 1, children
    return children.pop()


def ended(pid: int, timeout_s: float = DEADLINE_S) -> bool:
    """Whether process pid is gone (or a zombie) within timeout_s."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] == "Z":
                return True
        except FileNotFoundError:
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGKILL])
def test_the_publisher_process_runs_idle_and_ends_with_its_sitl(spawn, stop):
    proc, driver = sitl(spawn, "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}")
    publisher = publisher_of(proc)
    assert os.sched_getscheduler(publisher) == os.SCHED_IDLE
    driver.run(10)
    proc.proc.send_signal(stop)
    assert proc.proc.wait(timeout=DEADLINE_S) == (0 if stop == signal.SIGTERM else -signal.SIGKILL)
    assert ended(publisher)


def test_zenoh_priority_normal(spawn):
    proc, driver = sitl(spawn, "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--zenoh-priority", "normal")
    assert os.sched_getscheduler(publisher_of(proc)) == os.SCHED_OTHER


@pytest.mark.parametrize("options, named", [
    (["--zenoh-listen", "garbage"], "garbage"),
    (["--zenoh-connect", "tcp/127.0.0.1"], "tcp/127.0.0.1"),
    (["--zenoh-config", "/nonexistent/zenoh.json5"], "zenoh.json5"),
    (["--zenoh-mode", "router"], "--zenoh-mode"),
    (["--zenoh-every", "0"], "--zenoh-every"),
    (["--zenoh-priority", "high"], "--zenoh-priority"),
])
def test_bad_zenoh_options_exit_2_with_one_line(options, named):
    done = subprocess.run([sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", *options],
                          capture_output=True, text=True, timeout=DEADLINE_S)
    assert done.returncode == 2 and done.stdout == ""
    assert len(done.stderr.splitlines()) == 1 and named in done.stderr, done.stderr


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT])
def test_signals_during_the_shutdown_are_ignored(spawn, stop):
    """One signal stops the SITL; the ones that follow while it closes its publisher change nothing."""
    proc, driver = sitl(spawn, "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}")
    driver.run(10)
    deadline = time.monotonic() + DEADLINE_S
    while proc.proc.poll() is None and time.monotonic() < deadline:
        proc.proc.send_signal(stop)
        time.sleep(0.005)
    assert proc.proc.wait(timeout=DEADLINE_S) == 0
    assert "Traceback" not in proc.proc.stderr.read()


WITHOUT_ZENOH = """
import sys

class RefuseZenoh:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] == "zenoh":
            raise ImportError("zenoh imported")

sys.meta_path.insert(0, RefuseZenoh())
from sitl.__main__ import main
sys.exit(main(sys.argv[1:]))
"""
"""`python -c WITHOUT_ZENOH ARGS...`: `python -m sitl ARGS...` where importing zenoh fails."""


def test_no_zenoh_runs_without_zenoh(spawn):
    proc = spawn("-c", WITHOUT_ZENOH, "--no-zenoh", "--listen", "udp:127.0.0.1:0")
    bundles = Driver(proc).run(3)
    assert sorted(bundles) == [0, DT_US, 2 * DT_US, 3 * DT_US]
    refused = subprocess.run([sys.executable, "-c", WITHOUT_ZENOH, "--listen", "udp:127.0.0.1:0",
                              "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"],
                             capture_output=True, text=True, timeout=DEADLINE_S)
    assert refused.returncode != 0 and "zenoh imported" in refused.stderr  # the wrapper does refuse it


def _accepting(port: int) -> None:
    """Until something listens on 127.0.0.1:port (bounded)."""
    deadline = time.monotonic() + DEADLINE_S
    while True:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        assert time.monotonic() < deadline, f"nothing listens on {port}"
        time.sleep(0.05)


def test_a_subscriber_listening_where_the_sitl_connects_has_its_first_frame(spawn):
    """The view's meeting point (sitl.zenoh_session.VIEW_ENDPOINT, here a free port): a SITL that
    connects there at start-up publishes its very first samples to the subscriber already there,
    with no resets to synchronise on."""
    meeting = free_tcp_port()
    watcher = spawn("-m", "sitl.watch", "--zenoh-listen", f"tcp/127.0.0.1:{meeting}",
                    "--zenoh-connect", f"tcp/127.0.0.1:{free_tcp_port()}", "--json")
    _accepting(meeting)
    _, driver = sitl(spawn, "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}",
                     "--zenoh-connect", f"tcp/127.0.0.1:{meeting}")
    driver.reset()
    driver.bundle()
    driver.step(0, [0.2] * 4)
    seen = [json.loads(watcher.line())["t_us"]]   # the start-up frame and the reset's, both of t_0
    while seen[-1] != DT_US:
        seen.append(json.loads(watcher.line())["t_us"])
    assert seen == [0] * (len(seen) - 1) + [DT_US] and len(seen) == 3
