"""Helpers of the SITL tests: the real process on a free loopback port, and a pymavlink UDP client.

The process is started with `--listen udp:127.0.0.1:0` and announces the port it got on stdout;
`running_sitl` always stops it (terminate, then kill).
"""
from __future__ import annotations

import contextlib
import select
import socket
import subprocess
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

from .processes import ROOT, stop_process

BUNDLE_TYPES = ["LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ACTUATOR_OUTPUT_STATUS", "HIL_STATE_QUATERNION"]
START_TIMEOUT_S = 20.0
SIGNING_EPOCH_S = 1420070400
"""MAVLink signing timestamps count 10 us units from 2015-01-01 00:00 UTC."""


def setup_signing(mav: mavlink2.MAVLink, key: bytes | None, sign_outgoing: bool) -> None:
    """What pymavlink's mavfile.setup_signing does, for a bare pymavlink MAVLink object."""
    if key is None:
        return
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.link_id = 0
    mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_S) * 100_000)


class SocketStub:
    """A UDP socket's stand-in for a link driven in-process (its `on_datagram` called directly):
    keeps every datagram sent, in order; nothing to read."""

    def __init__(self):
        self.sent: list[bytes] = []

    def setblocking(self, flag: bool) -> None:
        pass

    def sendto(self, data: bytes, addr) -> None:
        self.sent.append(data)


class SitlProcess:
    def __init__(self, *args: str):
        cmd = [sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", "--no-zenoh", "--no-gcs-stream", *args]
        self._err = None
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], START_TIMEOUT_S)
        line = self.proc.stdout.readline() if ready else ""
        if "listening on udp:" not in line:
            self.stop()
            raise RuntimeError(f"SITL did not start: {line!r} {self.proc.stderr.read()!r}")
        self.port = int(line.split("udp:")[1].split()[0].rsplit(":", 1)[1])
        self.addr = ("127.0.0.1", self.port)

    def stop(self) -> tuple[int, str]:
        """Terminate (kill after 5 s); returns (exit code, stderr)."""
        stop_process(self.proc)
        if self._err is None:
            self._err = self.proc.stderr.read()
            self.proc.stdout.close()
            self.proc.stderr.close()
        return self.proc.returncode, self._err


@contextlib.contextmanager
def running_sitl(*args: str):
    """The SITL for a `with` block; afterwards it must have exited cleanly (status 0, no traceback)."""
    sitl = SitlProcess(*args)
    try:
        yield sitl
    finally:
        rc, err = sitl.stop()
    assert rc == 0 and "Traceback" not in err, (rc, err)


class Client:
    """A MAVLink 2 peer on its own UDP socket; messages are kept per datagram."""

    def __init__(self, addr, sysid: int = 255, key: bytes | None = None, send_key: bytes | None = None):
        self.addr = addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.enc = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.dec = mavlink2.MAVLink(None)
        self.dec.robust_parsing = True
        setup_signing(self.enc, send_key or key, sign_outgoing=True)
        setup_signing(self.dec, key, sign_outgoing=False)
        self.pending: list = []
        self.drove = False
        """A reset or step was sent: close() gives the vehicle up (MAV_CMD_RELEASE), as a script does."""

    def close(self):
        """Give the vehicle up if this client drove it (MAV_CMD_RELEASE until acknowledged, a few
        tries: through a lossy relay one may be lost), so that the next test's client drives at once."""
        if self.drove:
            for _ in range(10):
                self.command(mavlink2.MAV_CMD_USER_4, target=0)
                try:
                    self.wait("COMMAND_ACK", timeout_s=0.2, pred=lambda m: m.command == mavlink2.MAV_CMD_USER_4)
                    break
                except TimeoutError:
                    continue
        self.sock.close()

    def send(self, msg, force_mavlink1: bool = False) -> None:
        self.send_raw(msg.pack(self.enc, force_mavlink1=force_mavlink1))
        self.enc.seq = (self.enc.seq + 1) & 0xFF

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def datagram(self, timeout_s: float) -> list | None:
        """The valid messages of the next datagram, None on timeout."""
        ready, _, _ = select.select([self.sock], [], [], timeout_s)
        if not ready:
            return None
        data, _ = self.sock.recvfrom(65535)
        msgs = self.dec.parse_buffer(data) or []
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def messages(self, timeout_s: float):
        """Every message arriving within timeout_s."""
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            for m in self.datagram(left) or []:
                yield m

    def wait(self, mtype: str, timeout_s: float = 5.0, pred=lambda m: True):
        for m in self.messages(timeout_s):
            if m.get_type() == mtype and pred(m):
                return m
        raise TimeoutError(f"no {mtype} within {timeout_s} s")

    def wait_datagram(self, mtype: str, timeout_s: float = 5.0, pred=lambda m: True) -> list:
        """All messages of the first datagram that holds a matching message."""
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            msgs = self.datagram(left) or []
            if any(m.get_type() == mtype and pred(m) for m in msgs):
                return msgs
        raise TimeoutError(f"no {mtype} within {timeout_s} s")

    def bundle(self, timeout_s: float = 5.0, time_usec: int | None = None) -> list:
        """The next state bundle (the four messages ending with HIL_STATE_QUATERNION, from one
        datagram), optionally the one of time_usec; asserts the contract's order."""
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            msgs = self.datagram(left) or []
            types = [m.get_type() for m in msgs]
            if "HIL_STATE_QUATERNION" in types:
                i = types.index("HIL_STATE_QUATERNION")
                assert types[i - 3:i + 1] == BUNDLE_TYPES, types
                b = msgs[i - 3:i + 1]
                if time_usec is None or b[3].time_usec == time_usec:
                    self.pending = msgs[:i - 3]
                    return b
        raise TimeoutError("no bundle")

    def heartbeat(self) -> None:
        self.send(mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def controls(self, time_usec: int, c4, mode: int = 0, flags: int = 0) -> None:
        self.drove = True
        self.send(mavlink2.MAVLink_hil_actuator_controls_message(time_usec, list(c4) + [0.0] * 12, mode, flags))

    def step(self, time_usec: int, c4, dt_us: int = 10_000, timeout_s: float = 5.0) -> list:
        self.controls(time_usec, c4)
        return self.bundle(timeout_s, time_usec=time_usec + dt_us)

    def command(self, command: int, *params: float, target: int = 1):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink2.MAVLink_command_long_message(target, 1, command, 0, *p))

    def reset(self) -> list:
        """MAV_CMD_USER_1: the ACK must come, then the bundle of t_0 (in that order)."""
        self.drove = True
        self.command(mavlink2.MAV_CMD_USER_1)
        end = time.monotonic() + 5.0
        while (left := end - time.monotonic()) > 0:
            msgs = self.datagram(left) or []
            types = [m.get_type() for m in msgs]
            if "COMMAND_ACK" in types:
                i = types.index("COMMAND_ACK")
                assert msgs[i].command == mavlink2.MAV_CMD_USER_1
                assert msgs[i].result == mavlink2.MAV_RESULT_ACCEPTED
                assert types[i + 1:i + 5] == BUNDLE_TYPES, types
                return msgs[i + 1:i + 5]
        raise TimeoutError("no reset ACK")

    def param_set(self, name: str, value: float, target: int = 1) -> None:
        self.send(mavlink2.MAVLink_param_set_message(target, 1, name.encode(), value, mavlink2.MAV_PARAM_TYPE_REAL32))

    def drops(self) -> dict[str, int]:
        """The drop counters (MAV_CMD_USER_2 -> STATUSTEXT 'DROP reason n')."""
        self.command(mavlink2.MAV_CMD_USER_2)
        msgs = self.wait_datagram("COMMAND_ACK", pred=lambda m: m.command == mavlink2.MAV_CMD_USER_2)
        out = {}
        for m in msgs:
            if m.get_type() == "STATUSTEXT" and m.text.startswith("DROP "):
                _, reason, n = m.text.split()
                out[reason] = int(n)
        out.pop("none", None)
        return out
