"""A raw pymavlink lock-step driver of a real SITL process (HIL_ACTUATOR_CONTROLS in, the state
bundle out), for the tests that check what the SITL publishes against what it sends."""
import math
import re
import socket

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from wire.bundle import MESSAGES as BUNDLE
from wire.commands import MAV_CMD_RESET

from .processes import Process

DEADLINE_S = 30.0
DT_US = 10000


class Driver:
    """The lock-step driver: pymavlink HIL_ACTUATOR_CONTROLS in, the state bundle of t_(k+1) out."""

    def __init__(self, sitl: Process):
        port = int(re.search(r"listening on udp:127\.0\.0\.1:(\d+)", sitl.line()).group(1))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.sock.settimeout(DEADLINE_S)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(self, msg) -> None:
        self.sock.send(msg.pack(self.mav))

    def bundle(self) -> dict:
        """The bundle's messages up to the next HIL_STATE_QUATERNION, by type (others skipped)."""
        got = {}
        while "HIL_STATE_QUATERNION" not in got:
            for msg in self.mav.parse_buffer(self.sock.recv(65535)) or []:
                if msg.get_type() in BUNDLE:
                    got[msg.get_type()] = msg
        return got

    def reset(self, sysid: int = 1) -> None:
        self.send(mavlink.MAVLink_command_long_message(sysid, 1, MAV_CMD_RESET, 0, 0, 0, 0, 0, 0, 0, 0))

    def step(self, t_us: int, controls) -> dict:
        self.send(mavlink.MAVLink_hil_actuator_controls_message(t_us, [*controls] + [0.0] * 12, 0, 0))
        bundle = self.bundle()
        assert bundle["HIL_STATE_QUATERNION"].time_usec == t_us + DT_US
        return bundle

    def run(self, steps: int) -> dict[int, dict]:
        """Reset, then `steps` frames of varying controls: the bundles by time_usec."""
        self.reset()
        bundles = {0: self.bundle()}
        for k in range(steps):
            controls = [0.135 + 0.02 * math.sin(k / 40.0 + i) for i in range(4)]
            bundle = self.step(k * DT_US, controls)
            bundles[bundle["HIL_STATE_QUATERNION"].time_usec] = bundle
        return bundles


def f32(values) -> list[float]:
    return [float(np.float32(v)) for v in values]
