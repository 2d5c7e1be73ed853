"""Process helpers of the tests: free loopback ports, child processes, stopping a process."""
from __future__ import annotations

import os
import queue
import socket
import subprocess
import sys
import threading

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
"""The repository root (the tests start the product's processes there)."""


def free_tcp_port() -> int:
    """A TCP port of the loopback interface that was free a moment ago (for Zenoh endpoints)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child_pids(pid: int) -> set[int]:
    """The running child processes of process `pid`, of all its threads (Linux /proc)."""
    return {int(child) for task in os.listdir(f"/proc/{pid}/task")
            for child in open(f"/proc/{pid}/task/{task}/children").read().split()}


def stop_process(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    """Terminate a child process, kill it if it has not exited after grace_s, and reap it."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def port_free(port: int, kind: int = socket.SOCK_STREAM) -> bool:
    """Whether a loopback port (TCP, or UDP with kind=socket.SOCK_DGRAM) can be bound right now, as
    a server binds it (a TCP port whose closed connections linger in TIME_WAIT is free)."""
    with socket.socket(socket.AF_INET, kind) as s:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


LINE_TIMEOUT_S = 30.0
"""How long Process.line waits for a line by default."""


class Process:
    """A child process whose stdout lines are read into a queue by a thread."""

    def __init__(self, *argv: str):
        self.proc = subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line)

    def line(self, timeout_s: float = LINE_TIMEOUT_S) -> str:
        try:
            return self.lines.get(timeout=timeout_s)
        except queue.Empty:
            raise AssertionError(f"no output from {self.proc.args[1:4]} within {timeout_s} s") from None

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=LINE_TIMEOUT_S)
