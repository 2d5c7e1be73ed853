"""A SITL of a profile (`--px4`, `--ardupilot`) on free loopback ports, its log in a file."""
from __future__ import annotations

import contextlib
import re
import select
import subprocess
import sys

from .processes import ROOT, stop_process

START_TIMEOUT_S = 20.0


class ProfileSitl:
    """`python -m sitl PROFILE_ARGS --listen udp:127.0.0.1:0 --no-zenoh ARGS`; stderr (the log)
    goes to log_path. Its first stdout line must hold `banner`; `ports` are the ports that line
    names (tcp:HOST:PORT or udp:HOST:PORT), in order."""

    def __init__(self, log_path, profile_args: tuple[str, ...], banner: str, *args: str):
        cmd = [sys.executable, "-m", "sitl", *profile_args, "--listen", "udp:127.0.0.1:0", "--no-zenoh",
               "--log-level", "info", *args]
        self.log_path = log_path
        self._log = open(log_path, "w")
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=self._log, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], START_TIMEOUT_S)
        line = self.proc.stdout.readline() if ready else ""
        if banner not in line:
            self.stop()
            raise RuntimeError(f"SITL did not start: {line!r} {self.log()!r}")
        self.ports = [int(p) for p in re.findall(r"(?:tcp|udp):[^\s,]*:(\d+)", line)]

    def log(self) -> str:
        self._log.flush()
        with open(self.log_path) as f:
            return f.read()

    def stop(self) -> None:
        stop_process(self.proc)
        self.proc.stdout.close()
        self._log.close()


class Px4Sitl(ProfileSitl):
    """`python -m sitl --px4`: PX4's TCP port, then the ground stations' UDP port."""

    def __init__(self, log_path, *args: str):
        super().__init__(log_path, ("--px4", "--px4-port", "0"), "PX4 link on tcp:", *args)
        self.tcp_port, self.udp_port = self.ports[:2]


class ArduPilotSitl(ProfileSitl):
    """`python -m sitl --ardupilot`: the JSON backend's UDP port, then the ground stations'."""

    def __init__(self, log_path, *args: str):
        super().__init__(log_path, ("--ardupilot", "--ardupilot-port", "0"), "ArduPilot JSON backend on udp:", *args)
        self.json_port, self.udp_port = self.ports[:2]


@contextlib.contextmanager
def running(kind: type[ProfileSitl], tmp_path, *args: str):
    """A SITL of `kind` for a `with` block, stopped afterwards; its log is tmp_path/sitl.log."""
    sitl = kind(tmp_path / "sitl.log", *args)
    try:
        yield sitl
    finally:
        sitl.stop()
