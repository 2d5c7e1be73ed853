"""A fake PX4: what PX4's simulator_mavlink does on its side of the TCP link, driven by a test."""
from __future__ import annotations

import select
import socket
import time

from pymavlink.dialects.v20 import common as mavlink2


class FakePx4:
    """What PX4's simulator_mavlink does on its side of the TCP link, driven by the test."""

    def __init__(self, port: int):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink2.MAVLink(None)
        self.pending: list = []

    def send(self, msg) -> None:
        self.sock.sendall(msg.pack(self.mav))

    def controls(self, time_usec: int, c=(0.0, 0.0, 0.0, 0.0)) -> None:
        self.send(mavlink2.MAVLink_hil_actuator_controls_message(time_usec, [*c] + [0.0] * 12, 1 | 128, 1))

    def heartbeat(self) -> None:
        self.send(mavlink2.MAVLink_heartbeat_message(0, 12, 128, 0, 0, 3))

    def recv(self, timeout_s: float = 2.0):
        """The next message, or None after timeout_s of silence."""
        deadline = time.monotonic() + timeout_s
        while not self.pending:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self.sock], [], [], left)
            if not ready:
                return None
            data = self.sock.recv(65536)
            if not data:
                return None
            self.pending += [m for m in self.parser.parse_buffer(data) or [] if not isinstance(m, mavlink2.MAVLink_bad_data)]
        return self.pending.pop(0)

    def collect(self, n_sensors: int, timeout_s: float = 10.0) -> list:
        """All messages up to and including the n-th HIL_SENSOR."""
        out, seen = [], 0
        deadline = time.monotonic() + timeout_s
        while seen < n_sensors and time.monotonic() < deadline:
            m = self.recv(deadline - time.monotonic())
            if m is None:
                break
            out.append(m)
            seen += m.get_type() == "HIL_SENSOR"
        return out

    def next_sensor(self, timeout_s: float = 2.0):
        while True:
            m = self.recv(timeout_s)
            if m is None or m.get_type() == "HIL_SENSOR":
                return m

    def drain(self, quiet_s: float = 0.3):
        """Read until quiet; the last HIL_SENSOR seen (None if none)."""
        last = None
        while (m := self.recv(quiet_s)) is not None:
            if m.get_type() == "HIL_SENSOR":
                last = m
        return last

    def lock(self):
        """Answer the stream once (PX4's first controls), then drain: the last sensor sent."""
        first = self.next_sensor()
        self.controls(first.time_usec)
        return self.drain()

    def close(self) -> None:
        self.sock.close()
