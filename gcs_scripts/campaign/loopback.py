"""A Dask cluster in miniature: a `dask scheduler` and N `dask worker` processes on loopback, the
way a real deployment runs them (for the tests, the bench, and a first try of `--scheduler`).

    with loopback.cluster(2) as c:      # c.address: tcp://127.0.0.1:PORT, c.workers: the processes
        ...

The scheduler binds a port the OS picks and says which in its log; each worker is one thread and
no nanny, so that killing its process kills the worker (a nanny would start it again). Logs go
to files in a temporary folder, never to a pipe nobody reads. Everything is stopped at the end.
"""
from __future__ import annotations

import contextlib
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

START_TIMEOUT_S = 60.0
ADDRESS = re.compile(r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)")


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen]


def _dask(args, log: Path) -> subprocess.Popen:
    with open(log, "wb") as f:
        return subprocess.Popen([sys.executable, "-m", "dask", *args], stdout=f, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


@contextlib.contextmanager
def cluster(n_workers: int, timeout_s: float = START_TIMEOUT_S):
    """A running Cluster of n_workers workers, stopped (and its port freed) on exit; RuntimeError if
    it is not up within timeout_s."""
    from dask.distributed import Client
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory(prefix="dask-loopback-") as tmp:
        try:
            log = Path(tmp) / "scheduler.log"
            procs.append(_dask(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"], log))
            deadline, address = time.monotonic() + timeout_s, None
            while address is None:
                if procs[0].poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"dask scheduler did not start: {log.read_text()[-2000:]}")
                time.sleep(0.1)
                found = ADDRESS.search(log.read_text())
                address = found and found[1]
            workers = [_dask(["worker", address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1",
                              "--no-dashboard", "--name", f"w{i}"], Path(tmp) / f"worker{i}.log")
                       for i in range(n_workers)]
            procs += workers
            with Client(address, timeout=f"{timeout_s}s") as client:
                client.wait_for_workers(n_workers, timeout=max(1.0, deadline - time.monotonic()))
            yield Cluster(address, procs[0], workers)
        finally:
            for p in reversed(procs):
                p.terminate()
            for p in reversed(procs):
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
