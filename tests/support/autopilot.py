"""A fake autopilot on loopback UDP for the autopilot client's tests.

It speaks as PX4 or ArduPilot (HEARTBEAT autopilot and custom_mode), answers arm, mode, take-off
(param7 above sea level for PX4, above home for ArduPilot), mission start and message-interval
commands (as PX4, OFFBOARD only once setpoints arrive: judged by the event, never by a time
window, so that a loaded machine cannot fail a test), serves the mission protocol (with dropped and
repeated messages on request; as PX4, an item without a position outside MAV_FRAME_MISSION is
MAV_MISSION_UNSUPPORTED) and flies a kinematic point at `speed_mps` toward its target, sim
time running `speedup` times the wall clock. A second port streams the true LOCAL_POSITION_NED,
as our SITL's ground-station link does.
"""
from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from gcs_scripts.autopilot import modes


NAV = {mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND}


class FakeAutopilot:
    """See the module's docstring. drop_requests: the item seqs whose first MISSION_REQUEST_INT is
    lost (asked again after 0.25 s, as the protocol's receiver does); repeat_requests: every request
    sent twice; refuse_arm: a STATUSTEXT, then DENIED."""

    def __init__(self, autopilot=modes.ARDUPILOT, drop_requests=(), repeat_requests=False, refuse_arm=None,
                 refuse_upload=None, silent=False, speed_mps=3.0, speedup=5.0):
        self.autopilot, self.silent = autopilot, silent
        self.drop_requests, self.repeat_requests = set(drop_requests), repeat_requests
        self.refuse_arm, self.refuse_upload = refuse_arm, refuse_upload
        self.speed_mps, self.speedup = speed_mps, speedup
        self.sock = self._socket()
        self.truth_sock = self._socket()
        self.port, self.truth_port = self.sock.getsockname()[1], self.truth_sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.peer = self.truth_peer = None
        self.mode, self.armed = modes.custom_mode(autopilot, "hold"), False
        self.pos = np.zeros(3)  # NED m
        self.target = None
        self.mission: list = []
        self.incoming: list = []  # the upload in progress
        self.expected = None
        self.current, self.running = 0, False
        self.t_s = 0.0
        self.setpoints = 0  # SET_POSITION_TARGET_LOCAL_NED messages received
        self.received: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _socket():
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        return s

    @property
    def address(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    @property
    def truth_address(self) -> str:
        return f"udpout:127.0.0.1:{self.truth_port}"

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
        self.truth_sock.close()

    # --- sending -------------------------------------------------------------------------------

    def send(self, msg) -> None:
        if self.peer and not self.silent:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def _request(self, seq: int) -> None:
        self.expected, self.requested_at = seq, time.monotonic()
        if seq in self.drop_requests:
            self.drop_requests.discard(seq)
            return
        for _ in range(2 if self.repeat_requests else 1):
            self.send(self.mav.mission_request_int_encode(255, 0, seq, 0))

    def _ack(self, cmd: int, result=mavlink.MAV_RESULT_ACCEPTED) -> None:
        self.send(self.mav.command_ack_encode(cmd, result))

    # --- handling -------------------------------------------------------------------------------

    def _handle(self, m) -> None:
        kind = m.get_type()
        self.received.append(kind)
        if kind == "COMMAND_LONG":
            self._command(m)
        elif kind == "MISSION_COUNT":
            if self.refuse_upload is not None:
                self.send(self.mav.mission_ack_encode(255, 0, self.refuse_upload, 0))
                return
            self.incoming = [None] * m.count
            if m.count == 0:
                self.mission = []
                self.send(self.mav.mission_ack_encode(255, 0, mavlink.MAV_MISSION_ACCEPTED, 0))
            else:
                self._request(0)
        elif kind == "MISSION_ITEM_INT" and self.expected is not None and m.seq == self.expected:
            if self.autopilot == modes.PX4 and m.command not in NAV and m.frame != mavlink.MAV_FRAME_MISSION:
                self.expected = None  # PX4 refuses an item without a position in any other frame
                return self.send(self.mav.mission_ack_encode(255, 0, mavlink.MAV_MISSION_UNSUPPORTED, 0))
            self.incoming[m.seq] = m
            if m.seq + 1 < len(self.incoming):
                self._request(m.seq + 1)
            else:
                self.mission, self.expected = self.incoming, None
                self.send(self.mav.mission_ack_encode(255, 0, mavlink.MAV_MISSION_ACCEPTED, 0))
        elif kind == "MISSION_REQUEST_LIST":
            self.send(self.mav.mission_count_encode(255, 0, len(self.mission), 0))
        elif kind == "MISSION_REQUEST_INT" and m.seq < len(self.mission):
            it = self.mission[m.seq]
            self.send(self.mav.mission_item_int_encode(255, 0, m.seq, it.frame, it.command, 0, it.autocontinue,
                                                       it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0))
        elif kind == "MISSION_CLEAR_ALL":
            self.mission = []
            self.send(self.mav.mission_ack_encode(255, 0, mavlink.MAV_MISSION_ACCEPTED, 0))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints += 1
            if self.mode == modes.custom_mode(self.autopilot, "offboard"):
                self.target = np.array([m.x, m.y, m.z])

    def _command(self, m) -> None:
        if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 and self.refuse_arm:
                self.send(self.mav.statustext_encode(mavlink.MAV_SEVERITY_CRITICAL, self.refuse_arm.encode()))
                return self._ack(m.command, mavlink.MAV_RESULT_DENIED)
            self.armed = bool(m.param1)
        elif m.command == mavlink.MAV_CMD_DO_SET_MODE:
            main, sub = int(m.param2), int(m.param3)
            mode = main << 16 | sub << 24 if self.autopilot == modes.PX4 else main
            if (self.autopilot == modes.PX4 and mode == modes.custom_mode(self.autopilot, "offboard")
                    and not self.setpoints):  # PX4: OFFBOARD only once setpoints stream
                return self._ack(m.command, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
            self.mode = mode
            if self.mode == modes.custom_mode(self.autopilot, "land"):
                self.target = np.array([self.pos[0], self.pos[1], 0.0])
        elif m.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return self._ack(m.command, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
            up_m = m.param7 - self.home[2] if self.autopilot == modes.PX4 else m.param7  # PX4: AMSL
            self.target = np.array([self.pos[0], self.pos[1], -up_m])
        elif m.command == mavlink.MAV_CMD_REQUEST_MESSAGE and m.param1 == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            self._ack(m.command)
            lat, lon, alt = (round(self.home[0] * 1e7), round(self.home[1] * 1e7), round(self.home[2] * 1e3))
            return self.send(self.mav.home_position_encode(lat, lon, alt, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))
        elif m.command == mavlink.MAV_CMD_MISSION_START:
            self.current, self.running = 1 if self.autopilot == modes.ARDUPILOT else 0, True
        elif m.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._ack(m.command, mavlink.MAV_RESULT_UNSUPPORTED)
        self._ack(m.command)

    # --- the vehicle -----------------------------------------------------------------------------

    def _fly(self, dt: float) -> None:
        if self.running and self.mode == modes.custom_mode(self.autopilot, "mission"):
            self._mission_step()
        if self.target is not None and self.armed:
            d = self.target - self.pos
            step = self.speed_mps * dt
            self.pos = self.target.copy() if np.linalg.norm(d) <= step else self.pos + d / np.linalg.norm(d) * step
        if self.armed and self.pos[2] >= 0.0 and self.target is not None and self.target[2] >= 0.0:
            self.armed, self.target, self.running = False, None, False  # landed: disarm

    def _mission_step(self) -> None:
        while self.current < len(self.mission) and self.mission[self.current].command not in NAV:
            self.current += 1
        if self.current >= len(self.mission):
            self.running = False
            return
        it = self.mission[self.current]
        north = math.radians(it.x * 1e-7 - self.home[0]) * 6378137.0
        east = math.radians(it.y * 1e-7 - self.home[1]) * 6378137.0 * math.cos(math.radians(self.home[0]))
        down = 0.0 if it.command == mavlink.MAV_CMD_NAV_LAND else -it.z
        self.target = np.array([north, east, down]) if it.command != mavlink.MAV_CMD_NAV_TAKEOFF \
            else np.array([self.pos[0], self.pos[1], down])
        if np.linalg.norm(self.target - self.pos) < 1e-3 and it.command != mavlink.MAV_CMD_NAV_LAND:
            self.send(self.mav.mission_item_reached_encode(self.current))
            self.current += 1
            self.send(self.mav.mission_current_encode(self.current))

    home = (47.397742, 8.545594, 488.0)

    def _stream(self) -> None:
        ms = int(self.t_s * 1e3)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, self.autopilot, base, self.mode, 4))
        landed = mavlink.MAV_LANDED_STATE_IN_AIR if self.pos[2] < -0.01 else mavlink.MAV_LANDED_STATE_ON_GROUND
        self.send(self.mav.extended_sys_state_encode(0, landed))
        self.send(self.mav.attitude_encode(ms, 0, 0, 0, 0, 0, 0))
        self.send(self.mav.mission_current_encode(self.current))
        position = self.mav.local_position_ned_encode(ms, *self.pos, 0, 0, 0)
        self.send(position)
        if self.truth_peer:
            self.truth_sock.sendto(position.pack(self.mav), self.truth_peer)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            for sock in (self.sock, self.truth_sock):
                try:
                    data, peer = sock.recvfrom(4096)
                except (BlockingIOError, OSError):
                    continue
                if sock is self.truth_sock:
                    self.truth_peer = peer
                    continue
                self.peer = peer
                for m in self.mav.parse_buffer(data) or []:
                    self._handle(m)
            now = time.monotonic()
            if self.expected is not None and now - self.requested_at > 0.25:
                self._request(self.expected)  # the protocol's retransmission: the item did not come
            if now - last >= 0.01:
                dt = (now - last) * self.speedup
                self.t_s += dt
                self._fly(dt)
                self._stream()
                last = now
            time.sleep(0.001)
