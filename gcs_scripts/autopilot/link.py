"""The connection to an autopilot's ground-station port, and the commands a mission needs.

Addresses: `udp:HOST:PORT` / `udpout:HOST:PORT` send to the autopilot first (the house spelling,
gcs_scripts.client.parse_address: PX4's 18570, a SITL's 14560), `udpin:HOST:PORT` listens where
the autopilot sends (PX4's and ArduPilot's 14550), `tcp:HOST:PORT` connects (ArduPilot's 5760).

Every wait is bounded by its own timeout and by the run's bound (`bound_s`: every wait ends by
then, with `TimeUp`, which no retry loop swallows); a command is sent up to `retries` times until a
COMMAND_ACK for it comes; a refusal raises `Refused` with the ACK's result and the autopilot's last
STATUSTEXT. An autopilot that cannot be reached or never sends a HEARTBEAT is a `NoAnswer` naming
its address and where the usual autopilots listen (HINT).
"""
from __future__ import annotations

import collections
import math
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ..client import parse_address
from . import modes


class AutopilotError(RuntimeError):
    """Base of this package's errors."""


class NoAnswer(AutopilotError):
    """Nothing (or not the awaited message) came within the timeout and retries."""


class Refused(AutopilotError):
    """The autopilot refused a request; the message carries its words."""


class TimeUp(AutopilotError):
    """The run's bound (Autopilot's bound_s) passed while waiting."""


HINT = ("is the autopilot running, and is this its ground-station port? PX4's SITL: udp:127.0.0.1:18570, "
        "ArduCopter's SITL: tcp:127.0.0.1:5760 (docs/missions.md)")


def connection_string(address: str) -> str:
    """pymavlink's connection string for `address` (see the module's docstring); ValueError if bad."""
    kind, _, rest = address.partition(":")
    if kind in ("udp", "udpout"):
        host, port = parse_address(address)
        return f"udpout:{host}:{port}"
    host, _, port = rest.rpartition(":")
    if kind not in ("tcp", "udpin") or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"bad autopilot address {address!r}: expected udp:HOST:PORT, udpout:HOST:PORT, "
                         "udpin:HOST:PORT or tcp:HOST:PORT")
    return address


def result_name(result: int) -> str:
    """MAV_RESULT_DENIED etc. for a COMMAND_ACK result."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry else f"MAV_RESULT {result}"


class Autopilot:
    """One autopilot (the first vehicle HEARTBEAT heard). Not thread-safe.

    timeout_s: how long one request waits for its answer; retries: how often it is sent; bound_s:
    wall-clock seconds from now after which every wait ends (TimeUp)."""

    def __init__(self, address: str, timeout_s: float = 1.0, retries: int = 5, source_system: int = 245,
                 bound_s: float = math.inf):
        self.address, self.timeout_s, self.retries = address, timeout_s, retries
        self.bound_s, self.deadline_s = bound_s, time.monotonic() + bound_s
        try:
            self.conn = mavutil.mavlink_connection(connection_string(address), source_system=source_system,
                                                   source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER,
                                                   autoreconnect=False, dialect="common", retries=0)
        except OSError as e:
            raise NoAnswer(f"cannot reach the autopilot at {address}: {e.strerror or e}; {HINT}") from None
        self.conn.mav.robust_parsing = True
        self.system = self.component = self.autopilot = None
        self.custom_mode, self.armed, self.landed_state = None, False, mavlink.MAV_LANDED_STATE_UNDEFINED
        self.texts: collections.deque[str] = collections.deque(maxlen=20)
        self.time_boot_ms: int | None = None  # the autopilot's clock, from its last timestamped message
        self.listeners: list = []  # callables given every message received
        self._last_heartbeat_s = 0.0

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- receiving ------------------------------------------------------------------------------

    def _heartbeat(self) -> None:
        """Our GCS HEARTBEAT, at most once a second (the autopilot's GCS failsafe wants one)."""
        if time.monotonic() - self._last_heartbeat_s >= 1.0:
            self._last_heartbeat_s = time.monotonic()
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _note(self, m) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.get_srcSystem() == self.system and m.type != mavlink.MAV_TYPE_GCS:
            self.custom_mode = m.custom_mode
            self.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "STATUSTEXT":
            self.texts.append(m.text)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        if getattr(m, "time_boot_ms", None) is not None and m.get_srcSystem() == self.system:
            self.time_boot_ms = m.time_boot_ms
        for listener in self.listeners:
            listener(m)

    def recv(self, timeout_s: float):
        """The next message within timeout_s (None if none), after noting what it says."""
        self._heartbeat()
        m = self.conn.recv_match(blocking=True, timeout=max(timeout_s, 0.0))
        if m is None or m.get_type() == "BAD_DATA":
            return None
        self._note(m)
        return m

    def wait(self, match, timeout_s: float, what: str):
        """The first message for which match(m) is true within timeout_s; NoAnswer naming `what`,
        or TimeUp if the run's bound comes first."""
        deadline = min(time.monotonic() + timeout_s, self.deadline_s)
        while (left := deadline - time.monotonic()) > 0:
            m = self.recv(min(left, 0.2))
            if m is not None and match(m):
                return m
        if deadline == self.deadline_s:
            raise TimeUp(f"no {what} from the autopilot at {self.address} before the run's bound of "
                         f"{self.bound_s:g} s ran out{self.last_words()}")
        raise NoAnswer(f"no {what} from the autopilot at {self.address} within {timeout_s:g} s{self.last_words()}")

    def last_words(self) -> str:
        """' (it said: TEXT)' with the autopilot's last STATUSTEXT, to end an error message; '' if none came."""
        return f" (it said: {self.texts[-1]!r})" if self.texts else ""

    # --- requests -------------------------------------------------------------------------------

    def connect(self, timeout_s: float = 30.0) -> str:
        """Wait for the vehicle's HEARTBEAT, take its system/component and autopilot; its name."""
        try:
            hb = self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.type != mavlink.MAV_TYPE_GCS
                           and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID, timeout_s, "HEARTBEAT")
        except (NoAnswer, TimeUp) as e:
            raise type(e)(f"{e}; {HINT}") from None
        self.system, self.component, self.autopilot = hb.get_srcSystem(), hb.get_srcComponent(), hb.autopilot
        self.conn.target_system, self.conn.target_component = self.system, self.component
        modes.custom_mode(self.autopilot, "hold")  # refuse an autopilot whose modes are unknown
        self._note(hb)
        return modes.NAMES[self.autopilot]

    def command(self, cmd: int, *params: float, what: str | None = None) -> None:
        """COMMAND_LONG (seven params, missing ones 0) until its COMMAND_ACK; Refused unless ACCEPTED
        (IN_PROGRESS waits on for the final ACK)."""
        what = what or mavlink.enums["MAV_CMD"][cmd].name
        p = (list(params) + [0.0] * 7)[:7]
        for confirmation in range(self.retries):
            self.conn.mav.command_long_send(self.system, self.component, cmd, confirmation, *p)
            try:
                ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, self.timeout_s, what)
                while ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
                                    10 * self.timeout_s, what)
            except NoAnswer:
                continue
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise Refused(f"{what} refused: {result_name(ack.result)}{self.last_words()}")
            return
        raise NoAnswer(f"no COMMAND_ACK for {what} from {self.address} after {self.retries} tries{self.last_words()}")

    def set_mode(self, role: str, timeout_s: float = 5.0) -> None:
        """MAV_CMD_DO_SET_MODE to the autopilot's mode for `role` (modes.MODES), then wait for a
        HEARTBEAT showing it."""
        mode = modes.custom_mode(self.autopilot, role)
        if self.autopilot == modes.PX4:
            main, sub = mode >> 16 & 0xFF, mode >> 24 & 0xFF
        else:
            main, sub = mode, 0
        self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub,
                     what=f"mode {role}")
        self.wait(lambda m: self.custom_mode == mode, timeout_s, f"HEARTBEAT in mode {role}")

    def arm(self, arm: bool = True, timeout_s: float = 5.0) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM, then a HEARTBEAT that shows it."""
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, float(arm), what="arm" if arm else "disarm")
        self.wait(lambda m: self.armed == arm, timeout_s, "HEARTBEAT armed" if arm else "HEARTBEAT disarmed")

    def arm_when_ready(self, timeout_s: float = 120.0) -> None:
        """Arm, retrying refusals (pre-arm checks, GPS not yet, EKF origin) until timeout_s."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return self.arm(True)
            except Refused:
                if time.monotonic() > min(deadline, self.deadline_s):
                    raise
                self.pump(min(2.0, max(0.0, self.deadline_s - time.monotonic())))

    def pump(self, duration_s: float) -> None:
        """Receive (and note) everything for duration_s."""
        deadline = time.monotonic() + duration_s
        while (left := deadline - time.monotonic()) > 0:
            self.recv(min(left, 0.2))

    def takeoff(self, altitude_m: float, home_amsl_m: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to altitude_m above home (ArduCopter in GUIDED, PX4 AUTO.TAKEOFF).
        param7 is the altitude above home for ArduCopter, above mean sea level for PX4 (home's
        altitude home_amsl_m, from HOME_POSITION, added)."""
        param7 = altitude_m + home_amsl_m if self.autopilot == modes.PX4 else altitude_m
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), param7,
                     what=f"take-off to {altitude_m:g} m")

    def land(self) -> None:
        """The autopilot's land mode."""
        self.set_mode("land")

    def wait_landed(self, timeout_s: float) -> None:
        """Until EXTENDED_SYS_STATE says ON_GROUND and the HEARTBEAT says disarmed (both autopilots
        disarm by themselves after landing)."""
        self.wait(lambda m: self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND and not self.armed,
                  timeout_s, "EXTENDED_SYS_STATE on ground and disarmed")

    def message_interval(self, message_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: message_id at rate_hz of the autopilot's clock."""
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz,
                     what=f"message interval of {message_id}")
