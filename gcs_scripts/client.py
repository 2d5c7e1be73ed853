"""A lock-step MAVLink 2 client of the SITL (`python -m sitl`), for users' own scripts.

It meets the SITL only on the wire (the contract of README's lock-step section): the SITL holds
the state at t_k; HIL_ACTUATOR_CONTROLS with time_usec == t_k steps it once and brings the state
bundle of t_(k+1) (LOCAL_POSITION_NED, ATTITUDE_QUATERNION, ACTUATOR_OUTPUT_STATUS, then
HIL_STATE_QUATERNION); a repeat of t_k after the step only re-sends that bundle. So the client
resends the same message after a timeout: a lost datagram, either way, neither stalls nor doubles
a step. Everything arrives in NED/FRD and float32; `State` gives it back in ENU/FLU
(vehicle.frames), float64 of the float32 values.

    from gcs_scripts.client import LockstepClient, SitlProcess
    with SitlProcess() as sitl, LockstepClient(sitl.address) as c:
        c.set_param("INIT_Z", 1.0)
        s = c.reset()
        for _ in range(100):
            s = c.step_volts((2.14, 2.14, 2.14, 2.14))
        print(s.t_s, s.pos_enu_m)

Errors: `NoAnswer` when nothing answers within the timeout and retries, `Rejected` when the SITL
refuses a command (a STATUSTEXT, a COMMAND_ACK other than ACCEPTED, a PARAM_SET left unchanged).
"""
from __future__ import annotations

import select
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from vehicle import Airframe, frames

from wire.controls import controls_from_volts

MAV_CMD_USER_1 = 31010
"""Reset to the INIT_* state at t = 0."""
DEFAULT_ADDRESS = "udp:127.0.0.1:14560"


class SitlError(RuntimeError):
    """Base of the client's errors."""


class NoAnswer(SitlError):
    """No SITL answered (nothing listening, or every retry lost)."""


class Rejected(SitlError):
    """The SITL refused a command; the message carries its reason."""


@dataclass(frozen=True)
class State:
    """One state bundle, converted back to the model's frames: world ENU, body FLU."""

    t_us: int
    pos_enu_m: tuple[float, float, float]
    vel_enu_mps: tuple[float, float, float]
    quat_wxyz_enu_flu: tuple[float, float, float, float]
    rates_radps_flu: tuple[float, float, float]
    volts_v: tuple[float, float, float, float]       # the voltages of the last frame, V
    rotor_radps: tuple[float, float, float, float]

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw), Z-Y-X, ENU/FLU."""
        return tuple(float(a) for a in frames.quat_to_euler(self.quat_wxyz_enu_flu))


def parse_address(address: str) -> tuple[str, int]:
    """'udp:HOST:PORT' -> (HOST, PORT); ValueError with a one-line reason otherwise."""
    kind, _, rest = address.partition(":")
    host, _, port = rest.rpartition(":")
    if kind != "udp" or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"bad address {address!r}: expected udp:HOST:PORT")
    return host, int(port)


class LockstepClient:
    """Drives one SITL vehicle frame by frame. Not thread-safe; one driver per vehicle."""

    def __init__(self, address: str = DEFAULT_ADDRESS, timeout_s: float = 0.5, retries: int = 10,
                 target_system: int = 1, source_system: int = 255):
        self.address = address
        self.timeout_s, self.retries = timeout_s, retries
        self.target_system = target_system
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.connect(parse_address(address))
        self._mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=mavlink.MAV_COMP_ID_MISSIONPLANNER)
        self._mav.robust_parsing = True
        self._pending: list = []
        self._last_text = ""  # the last STATUSTEXT received: the SITL's reason for a refusal
        self.state: State | None = None

    # --- the public operations ---------------------------------------------------------------

    def connect(self) -> State:
        """Make ourselves known (HEARTBEAT) and get the state bundle of the current t_k."""
        hb = self._mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.state = self._exchange(hb, lambda t: True, "HEARTBEAT", rejectable=False)
        return self.state

    def reset(self) -> State:
        """MAV_CMD_USER_1: back to the INIT_* state at t = 0, wind reseeded; returns the state of t_0."""
        cmd = self._mav.command_long_encode(self.target_system, 0, MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0)
        for _ in range(self.retries):
            self._send(cmd)
            ack = self._await(lambda m: m.get_type() == "COMMAND_ACK" and m.command == MAV_CMD_USER_1)
            if ack is None:
                continue
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise Rejected(f"reset refused by the SITL at {self.address} (MAV_RESULT {ack.result})")
            bundle = self._await_bundle(lambda t: t == 0, rejectable=False)
            if bundle is not None:
                self.state = bundle
                return bundle
        raise self._no_answer("reset (MAV_CMD_USER_1)")

    def step_controls(self, controls) -> State:
        """One frame with four normalised controls in [0, 1] (float32 on the wire); the state of t_(k+1)."""
        if self.state is None:
            self.connect()
        t_k = self.state.t_us
        c = [float(v) for v in np.asarray(controls, dtype=np.float32)]
        msg = self._mav.hil_actuator_controls_encode(t_k, c + [0.0] * 12, 0, 0)
        self.state = self._exchange(msg, lambda t: t > t_k, f"HIL_ACTUATOR_CONTROLS at t = {t_k} us", rejectable=True)
        return self.state

    def step_volts(self, volts_v, airframe: Airframe | None = None) -> State:
        """One frame with four voltages, sent as controls (V - Vmin) / (Vmax - Vmin) of `airframe`
        (the paper's by default: it must match the SITL's SIM_VMIN, SIM_VMAX)."""
        return self.step_controls(controls_from_volts(volts_v, airframe or Airframe()))

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET, confirmed by PARAM_VALUE; returns the value the SITL holds (float32)."""
        wanted = float(np.float32(value))
        msg = self._mav.param_set_encode(self.target_system, 0, name.encode(), wanted, mavlink.MAV_PARAM_TYPE_REAL32)
        self._last_text = ""
        got = self._param_exchange(msg, name, f"PARAM_SET {name}")
        if got != wanted:  # refused: the SITL's STATUSTEXT with the reason follows the PARAM_VALUE
            self._await(lambda m: m.get_type() == "STATUSTEXT")
            raise Rejected(f"the SITL refused {name} = {value:g} and keeps {got:g}"
                           + (f": {self._last_text}" if self._last_text else ""))
        return got

    def get_param(self, name: str) -> float:
        """PARAM_REQUEST_READ by name; the value the SITL holds."""
        msg = self._mav.param_request_read_encode(self.target_system, 0, name.encode(), -1)
        return self._param_exchange(msg, name, f"PARAM_REQUEST_READ {name}")

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> "LockstepClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- the wire --------------------------------------------------------------------------

    def _send(self, msg) -> None:
        try:
            self._sock.send(msg.pack(self._mav))
        except ConnectionRefusedError:
            pass  # an ICMP error from an earlier datagram: nothing listens (yet); the retries decide

    def _messages(self, deadline: float):
        """Messages received until the deadline (each as soon as it arrives)."""
        while True:
            while self._pending:
                yield self._pending.pop(0)
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._sock], [], [], left)[0]:
                return
            try:
                data = self._sock.recv(65535)
            except ConnectionRefusedError:
                continue
            self._pending.extend(m for m in (self._mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA")

    def _await(self, match):
        """The first message that matches, within one timeout; None if none came."""
        for m in self._messages(time.monotonic() + self.timeout_s):
            self._note(m)
            if match(m):
                return m
        return None

    def _note(self, m) -> None:
        if m.get_type() == "STATUSTEXT":
            self._last_text = m.text.rstrip("\x00") if isinstance(m.text, str) else m.text.decode(errors="replace")

    def _await_bundle(self, accept, rejectable: bool):
        """The next complete bundle whose time accept()s, within one timeout; None if none came.
        If rejectable, a STATUSTEXT "rejected: ..." followed by a bundle (the SITL re-sends the
        state it keeps) raises Rejected."""
        parts: dict = {}
        rejection = ""
        for m in self._messages(time.monotonic() + self.timeout_s):
            self._note(m)
            kind = m.get_type()
            if kind == "STATUSTEXT" and self._last_text.lower().startswith("rejected"):
                rejection = self._last_text
            elif kind in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ACTUATOR_OUTPUT_STATUS"):
                parts[kind] = m
            elif kind == "HIL_STATE_QUATERNION":
                if rejectable and rejection:
                    raise Rejected(f"the SITL at {self.address} {rejection}")
                state = _state_from(m, parts) if accept(m.time_usec) else None
                if state is not None:
                    return state
                parts = {}
        return None

    def _exchange(self, msg, accept, what: str, rejectable: bool) -> State:
        for _ in range(self.retries):
            self._send(msg)
            bundle = self._await_bundle(accept, rejectable)
            if bundle is not None:
                return bundle
        raise self._no_answer(what)

    def _param_exchange(self, msg, name: str, what: str) -> float:
        for _ in range(self.retries):
            self._send(msg)
            pv = self._await(lambda m: m.get_type() == "PARAM_VALUE" and _param_name(m) == name)
            if pv is not None:
                return float(pv.param_value)
        raise self._no_answer(what)

    def _no_answer(self, what: str) -> NoAnswer:
        return NoAnswer(f"no SITL answered {what} at {self.address} "
                        f"({self.retries} tries, {self.timeout_s:g} s each)")


def _param_name(m) -> str:
    pid = m.param_id
    return (pid.decode(errors="replace") if isinstance(pid, bytes) else pid).rstrip("\x00")


def _state_from(hsq, parts: dict) -> State | None:
    """A State from a HIL_STATE_QUATERNION and the three messages before it, if all are of its time."""
    lpn, att, aos = (parts.get(k) for k in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ACTUATOR_OUTPUT_STATUS"))
    t_ms = hsq.time_usec // 1000
    if lpn is None or att is None or aos is None or lpn.time_boot_ms != t_ms or att.time_boot_ms != t_ms \
            or aos.time_usec != hsq.time_usec:
        return None
    return State(
        t_us=hsq.time_usec,
        pos_enu_m=frames.ned_to_enu((float(lpn.x), float(lpn.y), float(lpn.z))),
        vel_enu_mps=frames.ned_to_enu((float(lpn.vx), float(lpn.vy), float(lpn.vz))),
        quat_wxyz_enu_flu=frames.quat_ned_frd_to_enu_flu(tuple(float(q) for q in (att.q1, att.q2, att.q3, att.q4))),
        rates_radps_flu=frames.frd_to_flu((float(att.rollspeed), float(att.pitchspeed), float(att.yawspeed))),
        volts_v=tuple(float(v) for v in aos.actuator[0:4]),
        rotor_radps=tuple(float(w) for w in aos.actuator[4:8]))


class SitlProcess:
    """`python -m sitl` on a loopback port the OS picks, as a child process; stopped on exit.

    The client imports nothing of sitl/: it starts the program as a user would, reads the one
    line it prints ("quadsitl: listening on udp:127.0.0.1:PORT sysid N") and checks it answers."""

    def __init__(self, extra_args=(), start_timeout_s: float = 20.0):
        self._args = [sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", "--no-zenoh", *extra_args]
        self._start_timeout_s = start_timeout_s
        self.proc: subprocess.Popen | None = None
        self.address = ""

    def __enter__(self) -> "SitlProcess":
        self._log = tempfile.TemporaryFile()  # a file, not a pipe: a chatty SITL never blocks on it
        self.proc = subprocess.Popen(self._args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._log)
        try:
            self.address = self._listening_line().split("listening on ")[1].split()[0]
            with LockstepClient(self.address, timeout_s=1.0, retries=max(1, int(self._start_timeout_s))) as probe:
                probe.connect()
        except BaseException:
            self.__exit__()
            raise
        return self

    def _listening_line(self) -> str:
        deadline = time.monotonic() + self._start_timeout_s
        while time.monotonic() < deadline:
            if select.select([self.proc.stdout], [], [], 0.1)[0]:
                line = self.proc.stdout.readline().decode(errors="replace")
                if "listening on " in line:
                    return line
                if not line:  # end of output: the program stopped
                    break
            elif self.proc.poll() is not None:
                break
        self._log.seek(0)
        err = self._log.read().decode(errors="replace").strip().splitlines()
        raise SitlError(f"the SITL ({' '.join(self._args[1:])}) did not start: "
                        f"{err[-1] if err else 'no listening line within %g s' % self._start_timeout_s}")

    def __exit__(self, *exc) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.proc.stdout.close()
        self._log.close()
