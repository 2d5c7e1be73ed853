"""`--instance N`: several SITLs on one machine with their default ports, MAVLink UDP 14560+N,
Zenoh tcp/127.0.0.1:7447+N (N > 0 connecting to 7447), PX4 TCP 4560+N, sysid N+1.

These tests use the real default ports: each first checks that they are free (a developer's own
SITL may hold them) and is skipped, saying which, if they are not. Every process is stopped.
Another SITL instance on this machine (a developer's `--instance 9`) connects to 7447 as ours do:
the tests' vehicles publish under a prefix of this run's own (PREFIX), so that a subscriber here
sees only them.
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import socket
import subprocess
import sys
import time

import pytest

from support.processes import ROOT, Process, port_free, stop_process
from support.px4 import FakePx4
from support.sitl import Client

DEADLINE_S = 30.0
DT_US = 10_000

MAVLINK_PORT, ZENOH_PORT, PX4_PORT = 14560, 7447, 4560
PREFIX = f"test-instances-{os.getpid()}"
NORMAL = ("--zenoh-priority", "normal")
"""The publishers at normal priority: these tests are about ports, and the SITLs must stop within
stop_process's grace on a busy machine (an idle publisher gets next to no CPU there)."""


def require_free(*ports: tuple[int, int]) -> None:
    """Skip unless every (port, socket kind) is free on the loopback interface."""
    taken = [f"{'udp' if kind == socket.SOCK_DGRAM else 'tcp'} {port}" for port, kind in ports
             if not port_free(port, kind)]
    if taken:
        pytest.skip(f"default ports in use here: {', '.join(taken)}")


def instance_ports(n: int, px4: bool = False) -> list[tuple[int, int]]:
    ports = [(MAVLINK_PORT + n, socket.SOCK_DGRAM), (ZENOH_PORT + n, socket.SOCK_STREAM)]
    return ports + [(PX4_PORT + n, socket.SOCK_STREAM)] if px4 else ports


@contextlib.contextmanager
def processes():
    """start(*argv) -> a Process of `python ARGV`; all are stopped (SIGTERM) afterwards."""
    started: list[Process] = []

    def start(*argv: str) -> Process:
        started.append(Process(*argv))
        return started[-1]
    try:
        yield start
    finally:
        for p in started:
            stop_process(p.proc)


def test_three_instances_with_default_ports_one_subscriber_sees_all():
    require_free(*(port for n in range(3) for port in instance_ports(n)))
    with processes() as start:
        sitls = [start("-m", "sitl", "--instance", str(n), "--zenoh-prefix", PREFIX, *NORMAL) for n in range(3)]
        for n, sitl in enumerate(sitls):
            assert sitl.line() == f"quadsitl: listening on udp:127.0.0.1:{MAVLINK_PORT + n} sysid {n + 1}\n"
        clients = [Client(("127.0.0.1", MAVLINK_PORT + n), sysid=255) for n in range(3)]
        watcher = start("-m", "sitl.watch", "--json", "--zenoh-prefix", PREFIX)  # connects to tcp/127.0.0.1:7447, instance 0's
        seen: set[str] = set()
        deadline = time.monotonic() + DEADLINE_S
        k = 0
        while seen != {"1", "2", "3"}:
            assert time.monotonic() < deadline, f"samples seen of vehicles {sorted(seen)} only"
            for client in clients:
                client.step(k * DT_US, [0.2] * 4)
            k += 1
            with contextlib.suppress(AssertionError):
                while True:
                    seen.add(json.loads(watcher.line(timeout_s=0.05))["vehicle_id"])
        query = subprocess.run([sys.executable, "-m", "sitl.watch", "--get", "--zenoh-prefix", PREFIX], capture_output=True, text=True,
                               timeout=DEADLINE_S)  # a fresh subscriber that knows instance 0 only
        assert sorted(json.loads(line)["vehicle_id"] for line in query.stdout.splitlines()) == ["1", "2", "3"]
        for client in clients:
            client.close()
        for sitl in sitls:
            stop_process(sitl.proc)
    assert [sitl.proc.returncode for sitl in sitls] == [0, 0, 0]


def test_px4_profile_ports_of_an_instance():
    n = 57
    require_free(*instance_ports(n, px4=True))
    with processes() as start:
        sitl = start("-m", "sitl", "--px4", "--instance", str(n), "--zenoh-prefix", PREFIX, *NORMAL)
        line = sitl.line()
        assert line == (f"quadsitl: PX4 link on tcp:127.0.0.1:{PX4_PORT + n}, ground stations on "
                        f"udp:127.0.0.1:{MAVLINK_PORT + n}, sysid {n + 1}\n")
        px4 = FakePx4(PX4_PORT + n)
        assert px4.next_sensor() is not None
        gcs = Client(("127.0.0.1", MAVLINK_PORT + n))
        gcs.heartbeat()
        assert gcs.wait("HEARTBEAT").get_srcSystem() == n + 1
        reply = subprocess.run([sys.executable, "-m", "sitl.watch", "--zenoh-connect",
                                f"tcp/127.0.0.1:{ZENOH_PORT + n}", "--get", "--vehicle", str(n + 1), "--zenoh-prefix", PREFIX],
                               cwd=ROOT, capture_output=True, text=True, timeout=DEADLINE_S)
        assert json.loads(reply.stdout)["vehicle_id"] == str(n + 1)
        gcs.close()
        px4.close()


@pytest.mark.parametrize("zenoh, port", [([], ZENOH_PORT), (["--no-zenoh"], MAVLINK_PORT)])
def test_a_second_sitl_on_the_same_ports_names_the_port_and_suggests_an_instance(zenoh, port):
    n = 63
    require_free(*instance_ports(n))
    with processes() as start:
        first = start("-m", "sitl", "--instance", str(n), *zenoh)
        assert "listening on" in first.line()
        second = subprocess.run([sys.executable, "-m", "sitl", "--instance", str(n), *zenoh],
                                cwd=ROOT, capture_output=True, text=True, timeout=DEADLINE_S)
    assert second.returncode == 2 and second.stdout == ""
    [line] = second.stderr.splitlines()
    assert line.startswith("quadsitl: error:") and "--instance N" in line
    assert re.search(rf"\b127\.0\.0\.1:{port + n}\b", line), line
