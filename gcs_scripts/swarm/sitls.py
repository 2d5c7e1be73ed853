"""The SITLs a swarm flies: started here as processes (never imported), or a running fleet.

- `fleet`: one `python -m sitl --fleet FILE` process serving every member (docs/fleet.md), the
  file written here: member i on instance K+i, its home offset (north, east) its start point;
- `separate`: one `python -m sitl --instance K+i --home LAT,LON,ALT` per member, its home the
  world origin moved by the member's offset;
- a running fleet (`--connect`): member i at the first member's port + i.

Each member then listens on udp:127.0.0.1:14560+K+i with system id K+i+1 (the udp profile's
instance rule, wire.fleet). The processes are stopped on exit, however the flight ended.
"""
from __future__ import annotations

import os
import re
import select
import subprocess
import sys
import tempfile
import time

from ..autopilot.paths import ned_to_latlon
from ..client import SitlError

BASE_PORT = 14560
"""The udp profile's MAVLink port of instance 0 (python -m sitl --instance K listens on 14560 + K)."""
DEFAULT_HOME = (47.397742, 8.545594, 488.0)
"""The world origin: `python -m sitl`'s default --home (lat deg, lon deg, alt m above mean sea level)."""
QUIET = ("--no-zenoh", "--no-gcs-stream")
"""What a member started here does not do: publish on Zenoh, stream to a ground station unasked."""


def member_addresses(instance: int, n: int, host: str = "127.0.0.1") -> list[tuple[str, int]]:
    """The (host, port) of members 0..n-1 of a fleet whose first member is `instance`."""
    return [(host, BASE_PORT + instance + i) for i in range(n)]


def member_home(offset_ne_m, origin=DEFAULT_HOME) -> str:
    """--home LAT,LON,ALT of a member whose home is `origin` moved by offset (north, east), m."""
    lat, lon, _ = ned_to_latlon(origin, (offset_ne_m[0], offset_ne_m[1], 0.0))
    return f"{lat:.9f},{lon:.9f},{origin[2]:g}"

START_S, START_PER_MEMBER_S = 30.0, 3.0
"""How long the processes may take to start, all at once: an interpreter's start-up is about a
CPU second, and N of them share the machine's cores."""


def fleet_file(instance: int, offsets_ne_m, origin=DEFAULT_HOME) -> str:
    """The fleet file (docs/fleet.md) of members on instances instance.. with these home offsets."""
    lines = ["[world]", f'home = "{origin[0]:.9f},{origin[1]:.9f},{origin[2]:g}"']
    for i, (north, east) in enumerate(offsets_ne_m):
        lines += ["", "[[vehicle]]", f"instance = {instance + i}", f"offset_m = [{float(north)!r}, {float(east)!r}]"]
    return "\n".join(lines) + "\n"


class _Processes:
    """SITL processes (context manager): started at once, each awaited until it prints the line
    that says it serves; all stopped on exit. Subclasses say which (`commands`) and what line
    (READY, a regular expression)."""

    READY = ""

    def __init__(self, instance: int, offsets_ne_m, extra_args=(), start_timeout_s: float | None = None):
        self.instance, self.offsets = instance, [tuple(map(float, o)) for o in offsets_ne_m]
        self.extra_args = tuple(extra_args)
        self.start_timeout_s = start_timeout_s or START_S + START_PER_MEMBER_S * len(self.offsets)
        self.procs: list[subprocess.Popen] = []
        self._logs = []

    @property
    def addresses(self) -> list[tuple[str, int]]:
        return member_addresses(self.instance, len(self.offsets))

    def commands(self) -> list[list[str]]:
        raise NotImplementedError

    def __enter__(self):
        try:
            for argv in self.commands():
                log = tempfile.TemporaryFile()  # a file, not a pipe: a chatty SITL never blocks on it
                self._logs.append(log)
                # stdout unbuffered: _await_ready selects on the pipe, and a buffered readline would
                # take the lines that came together (a late reader) and leave the ready one unseen
                self.procs.append(subprocess.Popen([sys.executable, "-m", "sitl", *argv, *QUIET, *self.extra_args],
                                                   stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=log,
                                                   bufsize=0))
            deadline = time.monotonic() + self.start_timeout_s
            for i, proc in enumerate(self.procs):
                self._await_ready(i, proc, deadline)
        except BaseException:
            self.__exit__()
            raise
        return self

    def _await_ready(self, i: int, proc: subprocess.Popen, deadline: float) -> None:
        while time.monotonic() < deadline:
            if select.select([proc.stdout], [], [], 0.1)[0]:
                line = proc.stdout.readline().decode(errors="replace")
                if re.search(self.READY, line):
                    return
                if not line:
                    break
            elif proc.poll() is not None:
                break
        self._logs[i].seek(0)
        err = self._logs[i].read().decode(errors="replace").strip().splitlines()
        raise SitlError(f"the SITL ({' '.join(proc.args[1:])}) did not start: "
                        f"{err[-1] if err else 'no line matching %r within %g s' % (self.READY, self.start_timeout_s)}")

    def __exit__(self, *exc) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
            proc.stdout.close()
        for log in self._logs:
            log.close()
        self.procs, self._logs = [], []
        self._cleanup()

    def _cleanup(self) -> None:
        """What a subclass removes when its processes stop."""


class SeparateSitls(_Processes):
    """N `python -m sitl --instance K+i --home LAT,LON,ALT` processes, member i's home the world
    origin moved by its offset."""

    READY = r"listening on "

    def commands(self) -> list[list[str]]:
        return [["--instance", str(self.instance + i), "--home", member_home(offset)]
                for i, offset in enumerate(self.offsets)]


class FleetSitl(_Processes):
    """One `python -m sitl --fleet FILE` process serving every member, FILE written here
    (`fleet_file`) and removed when it stops."""

    READY = r"^quadsitl: fleet \S* ?of \d+ members"
    """The line once every member is spawned ("quadsitl: fleet fleet0 of 3 members, strict world");
    each member's own "listening on" line comes before it."""

    def commands(self) -> list[list[str]]:
        fd, self._path = tempfile.mkstemp(prefix="swarm-fleet-", suffix=".toml")
        with os.fdopen(fd, "w") as f:
            f.write(fleet_file(self.instance, self.offsets))
        return [["--fleet", self._path]]

    def _cleanup(self) -> None:
        path = getattr(self, "_path", None)
        if path and os.path.exists(path):
            os.unlink(path)
