"""The PX4 link: our vehicle as the simulator of a PX4 SITL, over TCP (the SITL is the server).

Per frame of dt (4 ms): wait for the frame's wall-clock slot (`speed` times real time), send the
sensors of t_k (HIL_SENSOR every frame, HIL_GPS at the GPS rate, HIL_STATE_QUATERNION at the
interval PX4 asked for), then, once PX4 has answered one HIL_ACTUATOR_CONTROLS, wait at most
`wait_s` for the controls of t_k (lockstep.py), and step with them. PX4's clock is the sim time:
after a reset the vehicle is stepped once with the motors off, so that the first HIL_SENSOR has
time_usec = dt > 0.

A new connection, or a HEARTBEAT after RESTART_SILENCE_S without any message (PX4 restarted),
resets the vehicle to its initial state (on the ground at home), the sensors to their seed and
the lock-step to free-run. While a connected PX4 is alive (a message within TAKEOVER_SILENCE_S),
a new connection is refused (closed at once, with a log line): a port scan does not end a flight;
a PX4 silent that long gives its place to the newcomer. While no PX4 is connected the vehicle
waits. The SITL's ground-station link (`gcs`, optional) is served all along.
"""
from __future__ import annotations

import logging
import socket
import time

from pymavlink.dialects.v20 import common as mavlink2

from sitl import datagrams
from sitl.core import MAX_INTERVAL_US, VehicleCore
from sitl.mavio import Decoder, Encoder
from sitl.sensors import SensorParams, SensorSuite

from . import messages
from .lockstep import Px4LockStep, Verdict
from .tcp import Connection

log = logging.getLogger("sitl.px4")

DEFAULT_WAIT_S = 0.1
RESTART_SILENCE_S = 1.0
TAKEOVER_SILENCE_S = 3.0
"""A connected PX4 silent this long (s of wall time) may be replaced by a new connection."""
IDLE_POLL_S = 0.05
MAX_LAG_S = 0.1
"""A pace that has fallen this far behind wall-clock time starts afresh instead of catching up."""
EXPIRY_LOG_PERIOD_S = 5.0
DEFAULT_STATE_INTERVAL_US = 5000
"""HIL_STATE_QUATERNION interval for a SET_MESSAGE_INTERVAL of 0 (the message's default rate)."""


class Px4Link:
    def __init__(self, core: VehicleCore, server: socket.socket, sensors: SensorParams,
                 wait_s: float = DEFAULT_WAIT_S, speed: float = 1.0, gcs=None, tlog=None,
                 clock=time.monotonic, utc_clock=time.time):
        self.core = core
        self.server = server
        server.setblocking(False)
        self.sensor_params = sensors
        self.wait_s = wait_s
        self.speed = speed
        self.gcs = gcs
        self.tlog = tlog
        self.clock = clock
        self.utc_clock = utc_clock
        self.encoder = Encoder(core.sysid, core.compid)
        self.lockstep = Px4LockStep()
        self.client: Connection | None = None
        self.stats = {"frames": 0, "waits_expired": 0, "stale_controls": 0, "rejected_controls": 0, "resets": 0}
        self._generation = 0
        self._last_rx_s = 0.0
        self._state_every: int | None = None
        self._controls_ready = False
        self._expired_since_log = 0
        self._next_expiry_log_s = 0.0
        self._next_refusal_log_s = 0.0
        self._reset("start")

    # --- loop --------------------------------------------------------------------------------------

    def serve_forever(self) -> None:
        while True:
            if self.client is None:
                self._pump(self.clock() + IDLE_POLL_S)
            else:
                self.frame()

    def frame(self) -> None:
        """One frame: pace (and let PX4 read what is queued), sensors of t_k, (locked) the controls
        of t_k, step. A reset or a lost connection on the way ends the frame without a step."""
        generation = self._generation

        def gone() -> bool:
            return self._generation != generation or self.client is None

        self._pump(self._slot_s(), stop=gone)
        while not gone() and self.client.backlogged:
            self._pump(self.clock() + IDLE_POLL_S, stop=lambda: gone() or not self.client.backlogged)
        if gone():
            return
        self._send_sensors()
        if self.lockstep.locked:
            self._controls_ready = False
            self._pump(self.clock() + self.wait_s, stop=lambda: self._controls_ready or gone())
            if gone():
                return
            if not self._controls_ready:
                self._expired()
        self.core.step(self.core.volts_from_controls(self.lockstep.controls))
        self.stats["frames"] += 1

    # --- pacing --------------------------------------------------------------------------------------

    def _slot_s(self) -> float:
        """Wall-clock time at which the current frame's sensors are due."""
        now = self.clock()
        dt_s = self.core.sim.params.integration.dt_s
        slot = self._pace_origin_s + (self.core.sim.k - self._pace_origin_k) * dt_s / self.speed
        if slot < now - MAX_LAG_S:
            self._pace_origin_s, self._pace_origin_k = now, self.core.sim.k
            return now
        return slot

    # --- sending -------------------------------------------------------------------------------------

    def _send_sensors(self) -> None:
        core, sim = self.core, self.core.sim
        out = [messages.hil_sensor(self.sensors.read_imu(sim), core.t_us)]
        if sim.k % self._gps_every == 0:
            fix = self.sensors.read_gps(sim, self._utc0_us + core.t_us)
            if fix is not None:   # None: the GPS off or dropped by a fault (sitl.sensors.faults)
                out.append(messages.hil_gps(fix))
        if self._state_every is not None and sim.k % self._state_every == 0:
            out.append(messages.hil_state_quaternion(core.state()))
        self._send(out)

    def _send(self, msgs) -> None:
        if self.client is not None:
            self.client.send([self.encoder.encode(m) for m in msgs])

    # --- input ---------------------------------------------------------------------------------------

    def _pump(self, until_s: float, stop=lambda: False) -> None:
        """Handle connections, PX4's messages and the ground-station link until `until_s` or `stop()`
        (at least one look, even when `until_s` has passed)."""
        while not stop():
            timeout = max(0.0, until_s - self.clock())
            rlist = [self.server] + ([self.client.sock] if self.client else []) + ([self.gcs.sock] if self.gcs else [])
            wlist = [self.client.sock] if self.client and self.client.wants_write else []
            readable, writable = datagrams.wait(rlist, timeout, wlist)
            if self.client is not None and self.client.sock in writable:
                self.client.flush()
            if self.client is not None and self.client.sock in readable:
                self._read_client()
            self._drop_closed_client()
            if self.server in readable:   # after the current PX4's input: a reconnecting PX4's close comes first
                self._accept()
            if self.gcs is not None:
                self.gcs.turn(0)
            self._drop_closed_client()
            if timeout == 0.0:
                break

    def _accept(self) -> None:
        try:
            sock, addr = self.server.accept()
        except OSError:
            return
        if self.client is not None and self.client.hung_up():
            self._drop_closed_client()
        if self.client is not None:
            silent_s = self.clock() - self._last_rx_s
            if silent_s < TAKEOVER_SILENCE_S:
                sock.close()
                self.core.drops["px4_connection_refused"] += 1
                if self.clock() >= self._next_refusal_log_s:
                    self._next_refusal_log_s = self.clock() + EXPIRY_LOG_PERIOD_S
                    log.warning("connection from %s:%d refused: PX4 at %s:%d is alive (a newcomer is taken "
                                "after %.0f s of its silence)", *addr[:2], *self.client.peer[:2], TAKEOVER_SILENCE_S)
                return
            log.warning("new PX4 connection from %s:%d replaces %s:%d, silent %.1f s", *addr[:2],
                        *self.client.peer[:2], silent_s)
            self.client.close()
        self.client = Connection(sock, Decoder(drops=self.core.drops), self.tlog)
        log.info("PX4 connected from %s:%d", *addr[:2])
        self._reset("PX4 connected")

    def _read_client(self) -> None:
        msgs = self.client.read()
        now = self.clock()
        for msg in msgs:
            silent_s = now - self._last_rx_s
            self._last_rx_s = now
            try:
                self._on_message(msg, silent_s)
            except Exception:  # a bug on one message must not take the vehicle down
                log.exception("internal error on %s", msg.get_type())
                self.core.drops["internal_error"] += 1

    def _drop_closed_client(self) -> None:
        if self.client is not None and self.client.closed:
            log.info("PX4 disconnected; the vehicle waits at t=%d us", self.core.t_us)
            self.client = None

    def _on_message(self, msg, silent_s: float) -> None:
        mid = msg.get_msgId()
        if mid == mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
            was_locked = self.lockstep.locked
            verdict = self.lockstep.on_controls(msg.time_usec, msg.controls, self.core.t_us)
            if verdict is Verdict.REJECT:
                self.stats["rejected_controls"] += 1
                self.core.drops["px4_nonfinite_controls"] += 1
                return
            if not was_locked:
                log.info("lock-step from t=%d us (first HIL_ACTUATOR_CONTROLS, time_usec %d)",
                         self.core.t_us, msg.time_usec)
            if verdict is Verdict.STEP:
                self._controls_ready = True
            else:
                self.stats["stale_controls"] += 1
        elif mid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            if silent_s >= RESTART_SILENCE_S:
                self._reset(f"HEARTBEAT after {silent_s:.1f} s of silence (PX4 restarted)")
        elif mid == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG:
            self._send([self._command(msg)])

    def _command(self, msg):
        """SET_MESSAGE_INTERVAL of HIL_STATE_QUATERNION: ACCEPTED; with an interval that is not a
        number in [-1, MAX_INTERVAL_US] (inf, NaN): DENIED; any other command: UNSUPPORTED."""
        interval = msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
        ok = interval and msg.param1 == mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION and -1 <= msg.param2 <= MAX_INTERVAL_US
        if ok:
            interval_us = DEFAULT_STATE_INTERVAL_US if msg.param2 == 0 else msg.param2
            dt_us = self.core.sim.params.integration.dt_s * 1e6
            self._state_every = None if interval_us < 0 else max(1, min(1 << 20, round(interval_us / dt_us)))
            log.info("HIL_STATE_QUATERNION every %s frames", self._state_every)
        result = (mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_DENIED if interval
                  else mavlink2.MAV_RESULT_UNSUPPORTED)
        return mavlink2.MAVLink_command_ack_message(msg.command, result)

    # --- reset and bookkeeping -----------------------------------------------------------------------

    def _reset(self, why: str) -> None:
        """The profile's vehicle (reset-time parameters set over the ground-station link cannot undo
        it), initial state, sensors reseeded, free-run; then one frame with the motors off (t = dt)."""
        core = self.core
        core.reset()
        self.sensors = SensorSuite(self.sensor_params, core.home, core.faults.sensors)
        self.lockstep.reset()
        self._state_every = None
        self._utc0_us = int(self.utc_clock() * 1e6)
        self._gps_every = max(1, round(1.0 / (self.sensor_params.gps.rate_hz * core.sim.params.integration.dt_s)))
        self._last_rx_s = self.clock()
        core.step(core.volts_from_controls(self.lockstep.controls))
        self._pace_origin_s, self._pace_origin_k = self.clock(), core.sim.k
        self._generation += 1
        self.stats["resets"] += 1
        log.info("reset (%s)", why)

    def _expired(self) -> None:
        self.stats["waits_expired"] += 1
        self._expired_since_log += 1
        now = self.clock()
        if now >= self._next_expiry_log_s:
            log.warning("no HIL_ACTUATOR_CONTROLS for t=%d us within %.0f ms (%d waits expired since the last "
                        "report); stepping with the last controls", self.core.t_us, self.wait_s * 1e3,
                        self._expired_since_log)
            self._expired_since_log = 0
            self._next_expiry_log_s = now + EXPIRY_LOG_PERIOD_S

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
