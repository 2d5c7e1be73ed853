"""Any sequence of SIGINT and SIGTERM ends an idle SITL within a second, cleanly (issue 24 #5):
exit status 0, no traceback, no "Signal N ignored due to race condition". Every sequence is sent
twenty times, to twenty SITL processes at once, forked from one that imported the SITL (a fresh
interpreter per run would cost a second each)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from support.processes import ROOT

REPEATS = 20
EXIT_WITHIN_S = 1.0
INT, TERM = signal.SIGINT, signal.SIGTERM
SEQUENCES = [(INT,), (TERM,), (INT, TERM), (TERM, INT), (INT, INT), (TERM, TERM), (INT, TERM, INT, TERM, TERM)]


class Forker:
    def __init__(self, directory):
        self.dir = directory
        self.proc = subprocess.Popen([sys.executable, os.path.join(ROOT, "tests", "support", "sitl_forker.py"),
                                      str(directory)], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True)

    def ask(self, line: str) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.proc.stdout.readline().strip()

    def spawn(self, *args: str) -> int:
        return int(self.ask("spawn " + " ".join(args)).split()[1])

    def wait(self, pid: int, timeout_s: float) -> int | None:
        answer = self.ask(f"wait {pid} {timeout_s}").split()
        return int(answer[2]) if answer[0] == "exit" else None

    def read(self, pid: int, suffix: str) -> str:
        path = self.dir / f"{pid}.{suffix}"
        return path.read_text() if path.exists() else ""

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(10)


@pytest.fixture(scope="module")
def forker(tmp_path_factory):
    f = Forker(tmp_path_factory.mktemp("signals"))
    yield f
    f.close()


def _ready(forker: Forker, pids: list[int], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not all("listening on udp:" in forker.read(pid, "out") for pid in pids):
        assert time.monotonic() < deadline, "a SITL did not start"
        time.sleep(0.02)


@pytest.mark.parametrize("sequence", SEQUENCES, ids=lambda s: "+".join(signal.Signals(n).name[3:] for n in s))
def test_any_signal_sequence_ends_the_sitl_within_a_second_cleanly(forker, sequence):
    pids = [forker.spawn("--listen", "udp:127.0.0.1:0", "--no-zenoh", "--realtime", "1") if i % 2 else
            forker.spawn("--listen", "udp:127.0.0.1:0", "--no-zenoh") for i in range(REPEATS)]   # idle, free-running
    try:
        _ready(forker, pids)
        sent_s = {}
        for pid in pids:
            for signum in sequence:
                os.kill(pid, signum)
            sent_s[pid] = time.monotonic()
        for pid in pids:
            status = forker.wait(pid, max(0.0, sent_s[pid] + EXIT_WITHIN_S - time.monotonic()))
            err = forker.read(pid, "err")
            assert status == 0, (pid, status, err)
            assert "Traceback" not in err and "race condition" not in err, err
    finally:
        for pid in pids:
            if forker.wait(pid, 0) is None:
                os.kill(pid, signal.SIGKILL)
                forker.wait(pid, 5)


def test_real_processes_with_their_worker_threads_end_on_int_then_term():
    """A SITL started as `python -m sitl` has the threads its imports start (numpy's BLAS workers),
    which the forked ones lack: a signal the kernel gave one of them used to leave select() asleep,
    and one arriving during the interpreter's finalization killed the process (-2, -15)."""
    procs = [subprocess.Popen([sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", "--no-zenoh"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(4)]
    try:
        for p in procs:
            assert "listening on udp:" in p.stdout.readline()
        for p in procs:
            p.send_signal(INT)
            p.send_signal(TERM)
        deadline = time.monotonic() + EXIT_WITHIN_S
        for p in procs:
            assert p.wait(max(0.01, deadline - time.monotonic())) == 0
            err = p.stderr.read()
            assert "Traceback" not in err and "race condition" not in err, err
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
