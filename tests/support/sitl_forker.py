"""SITL processes at the cost of a fork: `python tests/support/sitl_forker.py DIR` imports the SITL
once, then serves its stdin line by line:

    spawn ARG...   fork a child that runs `python -m sitl ARG...` (sitl.__main__.main), its stdout
                   and stderr in DIR/PID.out and DIR/PID.err; answers `spawned PID`
    wait PID S     wait at most S seconds for the child to end; answers `exit PID STATUS` (the
                   exit code, -N for signal N) or `running PID`

Each child is a whole SITL process (its own signal handlers, sockets and shutdown); only the
imports are shared. The forker itself runs no thread, so forking it is safe."""
from __future__ import annotations

import os
import sys
import time

sys.path[0] = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# the repository root, not this folder (whose sitl.py would hide the package)
from sitl.__main__ import main  # noqa: E402


def _spawn(directory: str, args: list[str]) -> int:
    pid = os.fork()
    if pid:
        return pid
    me = os.getpid()
    for fd, suffix in ((1, "out"), (2, "err")):
        f = os.open(os.path.join(directory, f"{me}.{suffix}"), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(f, fd)
        os.close(f)
    sys.stdout = os.fdopen(1, "w", buffering=1)
    sys.stderr = os.fdopen(2, "w", buffering=1)
    try:
        code = main(args)
    except BaseException:
        import traceback
        traceback.print_exc()
        code = 70
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


_ENDED: dict[int, int] = {}
"""pid -> exit status of the children reaped."""


def _wait(pid: int, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while True:
        if pid not in _ENDED:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                _ENDED[pid] = os.waitstatus_to_exitcode(status)
        if pid in _ENDED:
            return f"exit {pid} {_ENDED[pid]}"
        if time.monotonic() >= deadline:
            return f"running {pid}"
        time.sleep(0.005)


def serve(directory: str) -> None:
    for line in sys.stdin:
        word, *rest = line.split()
        if word == "spawn":
            print(f"spawned {_spawn(directory, rest)}", flush=True)
        elif word == "wait":
            print(_wait(int(rest[0]), float(rest[1])), flush=True)


if __name__ == "__main__":
    serve(sys.argv[1])
