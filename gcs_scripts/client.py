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

Addresses follow pymavlink's and MAVProxy's spelling, seen from the client:

- `udpout:HOST:PORT`: the SITL's address; the client sends to it first (as MAVProxy's
  `--master=udpout:HOST:PORT`) and hears the answers on the same socket;
- `udp:HOST:PORT`: here the same as `udpout:`, as the client has always read it. On the SITL's
  side (`python -m sitl --listen udp:HOST:PORT`, and its line "listening on udp:HOST:PORT") it is
  where the SITL binds and waits, i.e. the address a client sends to. pymavlink's own `udp:` would
  instead listen on HOST:PORT, which cannot work here: the SITL never speaks first. For the same
  reason `udpin:` is refused.

The client targets (PARAM_SET, PARAM_REQUEST_READ, COMMAND_LONG) the system id it is given, or by
default the one of the first HEARTBEAT the SITL sends after `connect()`.

Errors (all `SitlError`): `NoAnswer` when nothing answers within the timeout and retries,
`TargetMismatch` when the SITL answers but ignores what we address to another system id,
`Rejected` when the SITL refuses a command (a STATUSTEXT, a COMMAND_ACK other than ACCEPTED, a
PARAM_SET left unchanged), with the SITL's STATUSTEXT when it sends one.
"""
from __future__ import annotations

import re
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

from wire import bundle as wire_bundle
from wire.commands import MAV_CMD_RELEASE, MAV_CMD_RESET, MAV_CMD_RESTORE_PARAMS
from wire.controls import controls_from_volts, padded

DEFAULT_ADDRESS = "udp:127.0.0.1:14560"
LEFT_TO_OTHERS = "stays: changed since by another"
"""The end of the SITL's STATUSTEXT for a parameter a restore leaves (another client's since)."""
DRAIN_DATAGRAMS = 256
"""Datagrams already arrived that a request drops at most before it is sent (a flood cannot hold it)."""
RELEASE_TRIES = 3
"""Tries of close()'s MAV_CMD_RELEASE at most (a vanished SITL costs that many timeouts)."""


class SitlError(RuntimeError):
    """Base of the client's errors."""


class NoAnswer(SitlError):
    """Nothing answered a request (nothing listening, or every retry lost)."""


class TargetMismatch(SitlError):
    """The SITL answered, but ignored what we addressed to another system id."""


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
    volts_v: tuple[float, ...]       # the voltages of the last frame, one per rotor, V
    rotor_radps: tuple[float, ...]

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw), Z-Y-X, ENU/FLU."""
        return tuple(float(a) for a in frames.quat_to_euler(self.quat_wxyz_enu_flu))


def parse_address(address: str) -> tuple[str, int]:
    """The SITL's (IPv4 address, port) from 'udpout:HOST:PORT' or 'udp:HOST:PORT' (the same on the
    client side, see the module's docstring); ValueError with a one-line reason otherwise."""
    kind, _, rest = address.partition(":")
    host, _, port = rest.rpartition(":")
    expected = "expected udpout:HOST:PORT or udp:HOST:PORT, the SITL's address"
    if kind == "udpin":
        raise ValueError(f"bad address {address!r}: udpin: would wait for the SITL to speak first, "
                         f"and it only answers; {expected}")
    if kind not in ("udpout", "udp") or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"bad address {address!r}: {expected}")
    try:
        ip = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)[0][4][0]
    except socket.gaierror as e:
        raise ValueError(f"bad address {address!r}: host {host!r} does not resolve ({e.strerror})") from None
    return ip, int(port)


class LockstepClient:
    """Drives one SITL vehicle frame by frame. Not thread-safe; one driver per vehicle.

    target_system: the SITL's MAVLink system id (1..255); None takes the one of the first
    HEARTBEAT the SITL sends. Each request is sent up to `retries` times, `timeout_s` apart.
    on_frame, if given, is called with the bytes of every MAVLink frame sent and of every one
    received, in that order (e.g. to write them to a tlog)."""

    def __init__(self, address: str = DEFAULT_ADDRESS, timeout_s: float = 0.5, retries: int = 10,
                 target_system: int | None = None, source_system: int = 255, on_frame=None):
        if target_system is not None and not 1 <= target_system <= 255:
            raise ValueError(f"target_system {target_system}: a MAVLink system id is 1..255")
        if not timeout_s > 0 or retries < 1:
            raise ValueError(f"timeout_s {timeout_s:g} and retries {retries}: both must be positive")
        self.address = address
        self.timeout_s, self.retries = timeout_s, retries
        self.target_system = target_system
        self.on_frame = on_frame
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.connect(parse_address(address))
        self._mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=mavlink.MAV_COMP_ID_MISSIONPLANNER)
        self._mav.robust_parsing = True
        self._pending: list = []
        self._heard_from: int | None = None       # the source system of the last message received
        self._heartbeat_from: int | None = None   # the source system of the first vehicle HEARTBEAT
        self._last_text = ""  # the last STATUSTEXT received: the SITL's reason for a refusal
        self._before: dict[str, float] = {}  # name -> value before this client's first change of it
        self._held: dict[str, float] = {}    # name -> value the SITL confirmed last
        self.left_to_others: set[str] = set()
        """Parameters the last restore_params() left as another client changed them since."""
        self._drove = False  # a reset or step was sent: close() gives the vehicle up (MAV_CMD_RELEASE)
        self.state: State | None = None

    # --- the public operations ---------------------------------------------------------------

    def connect(self) -> State:
        """Make ourselves known (HEARTBEAT) and get the state bundle of the current t_k; without a
        target_system, take the system id of the SITL's first HEARTBEAT."""
        hb = self._mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.state = self._exchange(hb, lambda t: True, "HEARTBEAT", rejectable=False)
        if self.target_system is None:
            self.target_system = self._sitl_system_id()
        return self.state

    def reset(self) -> State:
        """MAV_CMD_RESET (MAV_CMD_USER_1): back to the INIT_* state at t = 0, wind reseeded; returns the state of t_0."""
        cmd = self._mav.command_long_encode(self._target(), 0, MAV_CMD_RESET, 0, 0, 0, 0, 0, 0, 0, 0)
        self._drove = True
        for _ in range(self.retries):
            self._send(cmd)
            ack = self._await(lambda m: m.get_type() == "COMMAND_ACK" and m.command == MAV_CMD_RESET)
            if ack is None:
                continue
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise Rejected(f"reset refused by the SITL at {self.address} (MAV_RESULT {ack.result}): "
                               f"{self._reason()}")
            bundle = self._await_bundle(lambda t: t == 0, rejectable=False)
            if bundle is not None:
                self.state = bundle
                return bundle
        raise self._no_answer("reset (MAV_CMD_USER_1)", targeted=True)

    def step_controls(self, controls) -> State:
        """One frame with one normalised control in [0, 1] per rotor (float32 on the wire); the state
        of t_(k+1)."""
        if self.state is None:
            self.connect()
        t_k = self.state.t_us
        self._drove = True
        msg = self._mav.hil_actuator_controls_encode(t_k, padded(np.asarray(controls, dtype=np.float32)), 0, 0)
        self.state = self._exchange(msg, lambda t: t > t_k, f"HIL_ACTUATOR_CONTROLS at t = {t_k} us", rejectable=True)
        return self.state

    def step_volts(self, volts_v, airframe: Airframe | None = None) -> State:
        """One frame with one voltage per rotor, sent as controls (V - Vmin) / (Vmax - Vmin) of `airframe`
        (the paper's by default: it must match the SITL's SIM_VMIN, SIM_VMAX)."""
        return self.step_controls(controls_from_volts(volts_v, airframe or Airframe()))

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET, confirmed by PARAM_VALUE; returns the value the SITL holds (float32). Before
        the first change of `name` it reads the value held then, for `changed_params`; from the
        moment the PARAM_SET is sent, `name` counts as changed to `value` (an interrupt before the
        PARAM_VALUE still restores it) until the SITL answers what it holds."""
        if name not in self._before:
            self._before[name] = self._held[name] = self.get_param(name)
        wanted = float(np.float32(value))
        msg = self._mav.param_set_encode(self._target(), 0, name.encode(), wanted, mavlink.MAV_PARAM_TYPE_REAL32)
        held, self._held[name] = self._held[name], wanted
        try:
            got = self._param_exchange(msg, name, f"PARAM_SET {name} = {value:g}", f"{name} = {value:g}", wanted)
        except Rejected:
            self._held[name] = held   # refused: the SITL keeps what it held
            raise
        self._held[name] = got
        return got

    def get_param(self, name: str) -> float:
        """PARAM_REQUEST_READ by name; the value the SITL holds."""
        msg = self._mav.param_request_read_encode(self._target(), 0, name.encode(), -1)
        return self._param_exchange(msg, name, f"PARAM_REQUEST_READ {name}", f"reading {name}")

    @property
    def changed_params(self) -> dict[str, tuple[float, float]]:
        """{name: (value before, value now)} of the parameters this client's set_param changed,
        in the order of their first change (float32 values, as the wire carries them)."""
        return {n: (b, self._held[n]) for n, b in self._before.items() if self._held[n] != b}

    def restore_params(self) -> dict[str, float]:
        """MAV_CMD_RESTORE_PARAMS: the SITL sets back the parameters this client changed where its
        change is the latest; where another client changed one since, its value stays that
        client's (a STATUSTEXT "NAME stays: changed since by another" before the ACK; the names
        in `left_to_others`), and that
        client's restore brings it back past both (docs/sitl.md, "Two clients on one vehicle").
        Returns {name: value held now} of those changed, the last changed first."""
        changed = list(reversed(self.changed_params))
        cmd = self._mav.command_long_encode(self._target(), 0, MAV_CMD_RESTORE_PARAMS, 0, 0, 0, 0, 0, 0, 0, 0)
        left = set()
        self._drain()
        for _ in range(self.retries):
            self._send(cmd)
            ack = None
            for m in self._messages(time.monotonic() + self.timeout_s):
                if m.get_type() == "STATUSTEXT" and self._last_text.endswith(LEFT_TO_OTHERS):
                    left.add(self._last_text.split()[0])
                elif m.get_type() == "COMMAND_ACK" and m.command == MAV_CMD_RESTORE_PARAMS:
                    ack = m
                    break
            if ack is None:
                continue
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise Rejected(f"the SITL at {self.address} refused to restore a parameter "
                               f"(MAV_RESULT {ack.result}): {self._reason()}")
            now = {name: self.get_param(name) for name in changed}
            self.left_to_others = left
            self._before.clear()
            self._held.clear()
            return now
        raise self._no_answer("MAV_CMD_RESTORE_PARAMS (MAV_CMD_USER_3)", targeted=True)

    def close(self) -> None:
        """Give the vehicle up if this client drove it (MAV_CMD_RELEASE, up to RELEASE_TRIES tries
        for its ACK: if all are lost, the role lapses after the SITL's --driver-lapse-s), and close
        the socket. The release and its ACK are not passed to on_frame: its recorder may be closed
        by then."""
        self.on_frame = None
        if self._drove and self.target_system is not None:
            cmd = self._mav.command_long_encode(self.target_system, 0, MAV_CMD_RELEASE, 0, 0, 0, 0, 0, 0, 0, 0)
            for _ in range(min(self.retries, RELEASE_TRIES)):
                self._send(cmd)
                if self._await(lambda m: m.get_type() == "COMMAND_ACK" and m.command == MAV_CMD_RELEASE):
                    break
        self._sock.close()

    def __enter__(self) -> "LockstepClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- the wire --------------------------------------------------------------------------

    def _target(self) -> int:
        if self.target_system is None:
            self.connect()
        return self.target_system

    def _send(self, msg) -> None:
        frame = msg.pack(self._mav)
        if self.on_frame is not None:
            self.on_frame(frame)
        try:
            self._sock.send(frame)
        except ConnectionRefusedError:
            pass  # an ICMP error from an earlier datagram: nothing listens (yet); the retries decide

    def _drain(self) -> None:
        """Note and drop what has arrived already (another client's PARAM_VALUE broadcasts, a
        bundle resent late), so that the answer awaited next is one to the request sent next."""
        for _ in range(DRAIN_DATAGRAMS):
            if not select.select([self._sock], [], [], 0)[0]:
                break
            self._receive()
        for _ in self._messages(time.monotonic()):
            pass

    def _receive(self) -> None:
        """One datagram's messages onto the pending ones (none if it was an ICMP error)."""
        try:
            data = self._sock.recv(65535)
        except ConnectionRefusedError:
            return
        self._pending.extend(m for m in (self._mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA")

    def _messages(self, deadline: float):
        """Messages received until the deadline (each as soon as it arrives), noted on the way."""
        while True:
            while self._pending:
                m = self._pending.pop(0)
                self._note(m)
                yield m
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._sock], [], [], left)[0]:
                return
            self._receive()

    def _note(self, m) -> None:
        if self.on_frame is not None:
            self.on_frame(bytes(m.get_msgbuf()))
        self._heard_from = m.get_srcSystem()
        kind = m.get_type()
        if kind == "STATUSTEXT":
            self._last_text = m.text.rstrip("\x00") if isinstance(m.text, str) else m.text.decode(errors="replace")
        elif kind == "HEARTBEAT" and m.type != mavlink.MAV_TYPE_GCS and self._heartbeat_from is None:
            self._heartbeat_from = m.get_srcSystem()

    def _reason(self) -> str:
        return self._last_text or "no reason given"

    def _await(self, match):
        """The first message that matches, within one timeout; None if none came."""
        for m in self._messages(time.monotonic() + self.timeout_s):
            if match(m):
                return m
        return None

    def _sitl_system_id(self) -> int:
        """The system id of the SITL's first HEARTBEAT (it sends one a second to each peer)."""
        deadline = time.monotonic() + self.retries * self.timeout_s
        if self._heartbeat_from is None:
            for _ in self._messages(deadline):
                if self._heartbeat_from is not None:
                    break
        if self._heartbeat_from is None:
            raise SitlError(f"the SITL at {self.address} answered but sent no HEARTBEAT within "
                            f"{self.retries * self.timeout_s:g} s, so its system id is unknown: give it "
                            "as the target system (--sysid)")
        return self._heartbeat_from

    def _await_bundle(self, accept, rejectable: bool):
        """The next complete bundle whose time accept()s, within one timeout; None if none came.
        If rejectable, a STATUSTEXT "rejected: ..." followed by a bundle (the SITL re-sends the
        state it keeps) raises Rejected."""
        parts: dict = {}
        rejection = ""
        for m in self._messages(time.monotonic() + self.timeout_s):
            kind = m.get_type()
            if kind == "STATUSTEXT" and self._last_text.lower().startswith("rejected"):
                rejection = self._last_text
            elif kind in wire_bundle.PARTS:
                parts[kind] = m
            elif kind == wire_bundle.CLOSING:
                if rejectable and rejection:
                    raise Rejected(f"the SITL at {self.address} {rejection}")
                state = _state_from(parts, m) if accept(m.time_usec) else None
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
        raise self._no_answer(what, targeted=False)

    def _param_exchange(self, msg, name: str, what: str, refused: str, wanted: float | None = None) -> float:
        """Send msg until the PARAM_VALUE of `name` (holding `wanted`, if given) comes; return its
        value. A warning STATUSTEXT naming `name` meanwhile is the SITL's refusal: Rejected. Other
        PARAM_VALUEs (other names, or a copy of an earlier one) and STATUSTEXTs pass by."""
        held = None
        self._drain()
        names_it = re.compile(rf"(?<![A-Z0-9_]){re.escape(name)}(?![A-Z0-9_])")
        for _ in range(self.retries):
            self._send(msg)
            for m in self._messages(time.monotonic() + self.timeout_s):
                kind = m.get_type()
                if kind == "PARAM_VALUE" and _param_name(m) == name:
                    held = float(m.param_value)
                    if wanted is None or held == wanted:
                        return held
                elif kind == "STATUSTEXT" and m.severity <= mavlink.MAV_SEVERITY_WARNING \
                        and names_it.search(self._last_text):
                    keeps = "" if held is None else f" and keeps {held:g}"
                    raise Rejected(f"the SITL at {self.address} refused {refused}{keeps}: {self._last_text}")
        if held is not None:
            raise Rejected(f"the SITL at {self.address} refused {refused} and keeps {held:g} (no reason given)")
        raise self._no_answer(what, targeted=True)

    def _no_answer(self, what: str, targeted: bool) -> SitlError:
        """The error for a request nothing answered: nothing heard at all, a request addressed to
        another system id than the SITL's, or a SITL that answered before and fell silent."""
        waited = f"within {self.retries * self.timeout_s:g} s ({self.retries} tries of {self.timeout_s:g} s)"
        if self._heard_from is None:
            return NoAnswer(f"no answer at all from {self.address} to {what} {waited}: is a SITL listening there?")
        sitl = self._heartbeat_from or self._heard_from
        if targeted and sitl != self.target_system:
            return TargetMismatch(f"the SITL at {self.address} answered but ignored {what}: target system "
                                  f"mismatch, we addressed system {self.target_system}, the SITL is system {sitl} "
                                  f"(target {sitl}, or give no system id to take the SITL's HEARTBEAT's)")
        return NoAnswer(f"the SITL at {self.address} (system {sitl}) answered before but not {what} {waited}")


def _param_name(m) -> str:
    pid = m.param_id
    return (pid.decode(errors="replace") if isinstance(pid, bytes) else pid).rstrip("\x00")


def _state_from(parts: dict, hsq) -> State | None:
    """A State from a HIL_STATE_QUATERNION and the three messages before it, if all are of its time."""
    b = wire_bundle.decode(parts, hsq)
    if b is None:
        return None
    return State(b.t_us, b.pos_enu_m, b.vel_enu_mps, b.quat_wxyz_enu_flu, b.rates_radps_flu, b.volts_v, b.rotor_radps)


class SitlProcess:
    """`python -m sitl` on a loopback port the OS picks, as a child process; stopped on exit.

    The client imports nothing of sitl/: it starts the program as a user would, reads the one
    line it prints ("quadsitl: listening on udp:127.0.0.1:PORT sysid N") and checks it answers. The
    SITL is the script's own: no Zenoh, no unasked ground-station stream (a QGroundControl on 14550
    does not see it)."""

    def __init__(self, extra_args=(), start_timeout_s: float = 20.0):
        self._args = [sys.executable, "-m", "sitl", "--listen", "udp:127.0.0.1:0", "--no-zenoh", "--no-gcs-stream",
                      *extra_args]
        self._start_timeout_s = start_timeout_s
        self.proc: subprocess.Popen | None = None
        self.address = ""

    def __enter__(self) -> "SitlProcess":
        self._log = tempfile.TemporaryFile()  # a file, not a pipe: a chatty SITL never blocks on it
        # stdout unbuffered: select() on it sees every line the SITL printed, none waiting in a buffer
        self.proc = subprocess.Popen(self._args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._log,
                                     bufsize=0)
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
