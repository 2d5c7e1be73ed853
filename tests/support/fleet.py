"""A fleet for the tests: `python -m sitl --fleet FILE` on free ports (its member tables bind
`listen = "udp:127.0.0.1:0"` and `autopilot_port = 0`), its members' ports read from the lines
each prints; a test never takes the instances' own ports, which other SITLs may hold), and a raw
lock-step driver of one member (Member)."""
from __future__ import annotations

import re
import socket

from pymavlink.dialects.v20 import common as mavlink

FREE = 'listen = "udp:127.0.0.1:0"\n'
"""A member table's line that binds a free port (a test never takes the instances' ports)."""


def table(profile: str = "udp", **keys) -> str:
    """One [[vehicle]] table on free ports; keys as TOML values (offset_m=[0.0, 2.0], ...)."""
    lines = [f'[[vehicle]]\nprofile = "{profile}"\n', FREE]
    if profile != "udp":
        lines.append("autopilot_port = 0\n")
    lines += [f"{name} = {value}\n" for name, value in keys.items()]
    return "".join(lines)


class Member:
    """A raw lock-step driver of one member: HIL_ACTUATOR_CONTROLS out, HIL_STATE_QUATERNION back."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.sock.settimeout(20)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.texts: list[str] = []
        """Every STATUSTEXT received."""
        self.last: dict[str, object] = {}
        """The last message of each type received."""

    def send(self, t_us: int, controls) -> None:
        self.sock.send(mavlink.MAVLink_hil_actuator_controls_message(t_us, [*controls] + [0.0] * 12, 0, 0).pack(self.mav))

    def state(self):
        """The next HIL_STATE_QUATERNION (raw bytes of its payload, and the message)."""
        while True:
            for msg in self.mav.parse_buffer(self.sock.recv(65535)) or []:
                self.last[msg.get_type()] = msg
                if msg.get_type() == "STATUSTEXT":
                    self.texts.append(msg.text)
                if msg.get_type() == "HIL_STATE_QUATERNION":
                    return bytes(msg.get_payload()), msg


class Fleet:
    """A `python -m sitl --fleet FILE` process and its members' ports by system id."""

    def __init__(self, spawn, path, n: int, *argv: str, zenoh: bool = False):
        self.process = spawn("-m", "sitl", *([] if zenoh else ["--no-zenoh"]), "--no-gcs-stream",
                             "--fleet", str(path), *argv)
        self.udp, self.autopilot = {}, {}
        ready = False
        while not ready or len(self.udp) < n:
            line = self.process.line()
            ready |= line.startswith("quadsitl: fleet ")
            found = re.search(r"on (udp|tcp):127\.0\.0\.1:(\d+)(?:, ground stations on udp:127\.0\.0\.1:(\d+))?,? "
                              r"sysid (\d+)", line)
            if found:
                kind, port, gcs, sysid = found.groups()
                if gcs is None:
                    self.udp[int(sysid)] = int(port)
                else:
                    self.udp[int(sysid)], self.autopilot[int(sysid)] = int(gcs), int(port)

    def kill(self) -> None:
        self.process.kill()


def write(tmp_path, text: str, name: str = "fleet.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path
