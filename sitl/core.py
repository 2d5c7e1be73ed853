"""The vehicle core: one Simulation and its MAVLink services, independent of any transport.

A link (the UDP lock-step link of sitl.server, the PX4 TCP link of sitl.profiles.px4) owns the
sockets and its own lock-step rule, and uses the core for everything else:

    core = VehicleCore(params, home, sysid, telemetry)
    core.accepts(msg)              # False (and counted) for messages addressed to another system
    core.step(volts_v)             # one frame; telemetry.frame(sim) is called
    core.submit(volts_v, then)     # the same, then() once stepped (a fleet member: when its world is there)
    core.volts_from_controls(c)    # controls[0..n-1] in [0, 1], one per rotor -> volts, float64
    core.bundle()                  # the state bundle of t_k, packed (sitl.mavio.Packed), once a frame
    core.state()                   # the state of t_k in NED/FRD and MAVLink units (bundle.VehicleState)
    core.handle(msg, stream, now_s)  # parameters, commands, streams, FTP -> replies to the sender
    core.set_param(msg)            # PARAM_SET -> (accepted, replies): a link sends an accepted one to all
    core.stream_messages(stream, now_s)  # the ground-station messages due for one peer
    core.heartbeat(active)
    core.reset_listeners.append(f)  # called after every reset (MAV_CMD_USER_1 or core.reset())
    core.require(vehicle)           # a profile's vehicle: vehicle(params) -> params, now and at every reset
    core.alert_listeners.append(f)  # f(STATUSTEXT) for every ground station (the vehicle held)
    core.held                       # None, or why the vehicle is held (its state left the finite range)
    core.drops                      # Counter of what was dropped and why (links add theirs)

Messages come back as pymavlink messages, the bundle of `bundle()` already packed (sitl.mavio.Packed
tuples); the link frames them (sitl.mavio.Encoder) for its peer.

A step whose state leaves the finite range (a component not finite, or components of total
magnitude STATE_LIMIT or more, as parameters inside their ranges can make it: INIT_VY=1000 with
DRAG_CDA_Y=10) is undone and the vehicle held: its state stays the last finite one while time goes
on (every link keeps its lock-step), a STATUSTEXT (CRITICAL) goes to every ground station and the
telemetry gets a `held` event. A reset (MAV_CMD_USER_1, or the autopilot's restart) ends the hold.
"""
from __future__ import annotations

import logging
from collections import Counter

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from vehicle import ParamError, Params, Simulation
from wire import params as wire_params
from wire.commands import MAV_CMD_REPORT_DROPS, MAV_CMD_RESET
from wire.controls import rotor_count, volts_from_controls

from . import bundle
from .faults import FaultState
from .gcs_stream import GcsStream
from .geo import Home

log = logging.getLogger("sitl")

_STATUSTEXT_LEN = 50
SENSORS = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink2.MAV_SYS_STATUS_AHRS | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
"""SYS_STATUS: present, enabled and healthy (rates, specific force and attitude are the model's own,
the motor voltages are applied every frame)."""
HEALTH = SENSORS | mavlink2.MAV_SYS_STATUS_GEOFENCE
"""SYS_STATUS health: 1 means no error, so the fence bit is set too: there is no fence (not present,
not enabled), hence no breach (as ArduPilot reports it; MAVProxy says "fence breach" otherwise)."""
BATTERY_SENSOR = mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
"""SYS_STATUS: present and enabled with the battery on, healthy above its cutoff voltage."""
STATE_LIMIT = 1e9
"""The sum of the state components' magnitudes (m, m/s, rad/s, A s ...) a step must stay under."""
MAX_INTERVAL_US = 3600e6
"""MAV_CMD_SET_MESSAGE_INTERVAL: the longest interval accepted (an hour); longer, inf or NaN: DENIED."""
_FTP_ACKED = (mavlink2.MAV_FTP_OPCODE_TERMINATESESSION, mavlink2.MAV_FTP_OPCODE_RESETSESSION)
_FTP_NOT_FOUND = (mavlink2.MAV_FTP_OPCODE_LISTDIRECTORY, mavlink2.MAV_FTP_OPCODE_OPENFILERO,
                  mavlink2.MAV_FTP_OPCODE_CALCFILECRC)


def _as_given(params: Params) -> Params:
    return params


class VehicleCore:
    def __init__(self, params: Params, home: Home, sysid: int, telemetry, compid: int = 1):
        self.requested = params
        """The parameters as set (what PARAM_VALUE reports); reset-time ones act at the next reset."""
        self.vehicle = _as_given
        """What the profile requires of every parameter set (`require`); none by default."""
        self.sim = Simulation(params)
        self.home = home
        self._projection = home.projection
        self.sysid = sysid
        self.compid = compid
        self.telemetry = telemetry
        self.reset_listeners: list = []
        self.alert_listeners: list = []
        self.held: str | None = None
        self.drops: Counter[str] = Counter()
        self._state = None
        self._frame = 0
        """Counts the frames and resets: what the cached state and bundle are of."""
        self._bundle: tuple = (-1, [])
        """(the _frame it was packed at, the packed bundle)."""
        telemetry.params(wire_params.values(self.requested))
        telemetry.frame(self.sim)
        self.faults = FaultState(self)
        """The fault timeline and the injected faults (sitl/faults.py)."""

    # --- time and stepping -----------------------------------------------------------------------

    @property
    def t_us(self) -> int:
        return self.sim.t_us

    @property
    def t_prev_us(self) -> int | None:
        """t_(k-1) in us, None at k = 0."""
        k = self.sim.k
        return None if k == 0 else round((k - 1) * self.sim.params.integration.dt_s * 1e6)

    @property
    def rotors(self) -> int:
        """The rotor count of the active airframe: HIL_ACTUATOR_CONTROLS.controls[:rotors] act."""
        return rotor_count(self.sim.params.airframe.frame)

    def volts_from_controls(self, controls) -> tuple[float, ...]:
        """The motor voltages of HIL_ACTUATOR_CONTROLS.controls (one per rotor) with the active
        SIM_VMIN, SIM_VMAX (`wire.controls`)."""
        return volts_from_controls(controls, self.sim.params.airframe)

    def step(self, volts_v) -> None:
        """One frame; a state that leaves the finite range holds the vehicle (module docstring)."""
        sim = self.sim
        if self.held is None:
            before, k = sim.state, sim.k
            try:
                sim.step(volts_v)
                stepped = True
            except (ArithmeticError, ValueError):  # math domain/overflow errors of a diverging model
                stepped = False
            self._settle(before, k, stepped)
        else:
            sim.k += 1
        self._framed()

    def batch_key(self):
        """What the next frame of this core shares with others' that can be integrated together
        (vehicle.Simulation.batch_key); None for a held vehicle or one that cannot."""
        return None if self.held is not None else self.sim.batch_key()

    @staticmethod
    def step_together(cores, volts) -> None:
        """One frame of each of `cores` (of one batch_key) with volts[i], on the batch core at once
        (vehicle.Simulation.step_together): each as its own `step` would be, bit for bit; where the
        batch cannot step (a non-finite voltage), each steps alone."""
        try:
            batch = Simulation.step_together([c.sim for c in cores], volts)
        except (ArithmeticError, ValueError):
            for c, v in zip(cores, volts):
                VehicleCore.step(c, v)
            return
        packed = bundle.packed_bundles(bundle.VehicleStates(batch, [c.home for c in cores],
                                                            [c._projection for c in cores]))
        for c, ok, b in zip(cores, _within_limit(batch.state), packed):
            if not ok:
                c._settle(c.sim._before, c.sim.k - 1, True)
            c._framed()
            if c.held is None:   # a held core's state is its last finite one: packed when asked
                c._bundle = (c._frame, b)

    def _settle(self, before, k: int, stepped: bool) -> None:
        """After a step from `before` at frame k: a state out of the finite range is undone and the
        vehicle held."""
        sim = self.sim
        if not (stepped and sum(map(abs, sim.state)) < STATE_LIMIT):   # False for NaN and inf too
            sim.set_state(before)
            sim.k = k + 1
            self._hold(f"held: state not finite at t={k * sim.params.integration.dt_s:.3f} s; reset to fly")

    def _framed(self) -> None:
        self._state = None
        self._frame += 1
        self.telemetry.frame(self.sim)
        self.faults.frame()

    def submit(self, volts_v, then) -> None:
        """The frame of a link that answers later: step with `volts_v`, then call `then()`. Alone
        that is at once; a fleet member (sitl.world) steps when its world reaches the frame's end."""
        self.step(volts_v)
        then()

    def _hold(self, why: str) -> None:
        self.held = why
        self.drops["state_not_finite"] += 1
        log.error("%s", why)
        alert = self.statustext(why, mavlink2.MAV_SEVERITY_CRITICAL, kind="held")
        for listener in self.alert_listeners:
            listener(alert)

    def require(self, vehicle) -> None:
        """The one hook through which a profile asks for the vehicle it needs: `vehicle(params)`
        returns the parameters made what the profile requires (its frame, ground contact, dt, the
        rest as given; validated). It applies to the requested parameters now (PARAM_VALUE and
        the telemetry report them; the simulation takes them at the next reset) and again before
        every reset, so that reset-time parameters set over a ground-station link cannot undo it.
        ParamError if it cannot."""
        self.vehicle = vehicle
        self.requested = vehicle(self.requested)
        self.telemetry.params(wire_params.values(self.requested))

    def reset(self) -> None:
        """Back to the INIT_* state at t = 0 with all requested parameters (made what the profile
        requires), wind reseeded."""
        self.requested = self.vehicle(self.requested)
        self.sim.reset(self.requested)
        self.held = None
        self._state = None
        self._frame += 1
        for listener in self.reset_listeners:
            listener()
        self.telemetry.frame(self.sim)
        self.telemetry.event("reset", "reset to t=0")

    # --- messages of the state -------------------------------------------------------------------

    def state(self) -> bundle.VehicleState:
        """The state of t_k in MAVLink's frames and units (cached until the next step or reset)."""
        if self._state is None:
            self._state = bundle.VehicleState(self.sim, self.home, self._projection)
        return self._state

    def bundle(self) -> list:
        """The bundle of t_k, packed (cached until the next frame or reset: a resend packs nothing)."""
        if self._bundle[0] != self._frame:
            self._bundle = (self._frame, bundle.packed_bundle(self.state()))
        return self._bundle[1]

    def heartbeat(self, active: bool):
        status = mavlink2.MAV_STATE_ACTIVE if active else mavlink2.MAV_STATE_STANDBY
        return mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_GENERIC, mavlink2.MAV_MODE_FLAG_HIL_ENABLED,
            0, status, 3)

    def statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_WARNING, kind: str | None = "statustext"):
        """A STATUSTEXT (cut to 50 characters); the telemetry hook sees it as an event of `kind`
        (None: no event)."""
        log.info("%s: %s", kind or "statustext", text)
        if kind is not None:
            self.telemetry.event(kind, text)
        return mavlink2.MAVLink_statustext_message(severity, text[:_STATUSTEXT_LEN].encode("ascii", "replace"))

    def message(self, msgid: int):
        """One message by id (streamable ones, HEARTBEAT, AUTOPILOT_VERSION), None if not offered."""
        s = self.state()
        if msgid == mavlink2.MAVLINK_MSG_ID_ATTITUDE:
            return bundle.attitude(s)
        if msgid == mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return bundle.global_position_int(s, self.home)
        if msgid == mavlink2.MAVLINK_MSG_ID_SYS_STATUS:
            return self._sys_status()
        if msgid == mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS:
            reading = bundle.battery_reading(self.sim)
            return None if reading is None else bundle.battery_status(reading)
        if msgid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat(False)
        if msgid == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        for m in bundle.state_bundle(s):
            if m.get_msgId() == msgid:
                return m
        return None

    def stream_messages(self, stream: GcsStream, now_s: float) -> list:
        """The messages due for one peer (BATTERY_STATUS only while the vehicle has a battery)."""
        return [m for m in map(self.message, stream.due(now_s)) if m is not None] + self.faults.notices(stream)

    def _sys_status(self):
        """SYS_STATUS: the sensors, the drop count as errors_comm and, with the battery on, its
        voltage (mV), current (cA) and remaining charge (%) and the battery sensor bit (healthy
        above the cutoff); without one, voltage 65535 and current and remaining -1 (unknown)."""
        errors = min(65535, sum(self.drops.values()))
        reading = bundle.battery_reading(self.sim)
        volts, amps, remaining = bundle.sys_status_battery(reading)
        present, health = SENSORS, HEALTH
        if reading is not None:
            present |= BATTERY_SENSOR
            health |= 0 if reading.below_cutoff else BATTERY_SENSOR
        return mavlink2.MAVLink_sys_status_message(present, present, health, 0, volts, amps, remaining,
                                                   0, errors, 0, 0, 0, 0)

    def _autopilot_version(self):
        caps = mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        return mavlink2.MAVLink_autopilot_version_message(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)

    # --- services --------------------------------------------------------------------------------

    def accepts(self, msg) -> bool:
        """False for a message addressed to another system (counted as 'foreign_target')."""
        target = getattr(msg, "target_system", 0)
        if target in (0, self.sysid):
            return True
        self.drops["foreign_target"] += 1
        return False

    def handle(self, msg, stream: GcsStream, now_s: float = 0.0) -> list:
        """Replies to the sender of a ground-station message (parameters, commands, streams, FTP);
        [] for messages that need no answer."""
        mid = msg.get_msgId()
        if mid == mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            return [self._param_value(s.name) for s in wire_params.TABLE]
        if mid == mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            return self._param_read(msg)
        if mid == mavlink2.MAVLINK_MSG_ID_PARAM_SET:
            return self.set_param(msg)[1]
        if mid == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG:
            return self._command(msg, stream, now_s)
        if mid == mavlink2.MAVLINK_MSG_ID_COMMAND_INT:
            return [self._ack(msg.command, mavlink2.MAV_RESULT_UNSUPPORTED)]
        if mid == mavlink2.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
            if msg.req_stream_id == mavlink2.MAV_DATA_STREAM_ALL:
                stream.set_all_rate_hz(msg.req_message_rate if msg.start_stop else 0, now_s)
            return []
        if mid == mavlink2.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL:
            return self._ftp(msg)
        return []

    def _param_value(self, name: str):
        spec = wire_params.BY_NAME[name]
        return mavlink2.MAVLink_param_value_message(
            name.encode("ascii"), wire_params.value_of(self.requested, spec), mavlink2.MAV_PARAM_TYPE_REAL32,
            len(wire_params.TABLE), wire_params.INDEX[name])

    def _param_read(self, msg) -> list:
        if msg.param_index >= 0:
            if msg.param_index < len(wire_params.TABLE):
                return [self._param_value(wire_params.TABLE[msg.param_index].name)]
            return [self.statustext(f"PARAM_REQUEST_READ: no index {msg.param_index}", kind="rejected")]
        if msg.param_id in wire_params.BY_NAME:
            return [self._param_value(msg.param_id)]
        return [self.statustext(f"PARAM_REQUEST_READ: unknown {msg.param_id}", kind="rejected")]

    def set_param(self, msg) -> tuple[bool, list]:
        """PARAM_SET: (True, [PARAM_VALUE]) when accepted, the answer every ground station should
        see; (False, replies for the setter only) when refused (PARAM_VALUE unchanged + STATUSTEXT)
        or unknown (STATUSTEXT)."""
        name = msg.param_id
        if name not in wire_params.BY_NAME:
            return False, [self.statustext(f"PARAM_SET: unknown {name}", kind="rejected")]
        value = wire_params.from_float32(msg.param_value)
        try:
            requested = wire_params.with_value(self.requested, name, value)
            active = wire_params.split_active(requested, self.sim.params)
            self.faults.check_params(active)
        except ParamError as e:
            self.drops["param_refused"] += 1
            return False, [self._param_value(name), self.statustext(f"refused {e}", kind="rejected")]
        self.requested = requested
        if active != self.sim.params:
            self.sim.set_params(active)
        self.telemetry.params(wire_params.values(self.requested))
        return True, [self._param_value(name)]

    def _ftp(self, msg) -> list:
        """MAVLink FTP without a file system: TerminateSession and ResetSessions are ACKed, opening,
        listing and CRC NAKed FileNotFound, anything else NAKed UnknownCommand, so that a client
        (MAVProxy's parameter download) falls back at once instead of retrying until it times out."""
        if msg.target_component not in (0, self.compid):
            return []
        opcode = msg.payload[3]
        if opcode in _FTP_ACKED:
            reply, data = mavlink2.MAV_FTP_OPCODE_ACK, []
        elif opcode in _FTP_NOT_FOUND:
            reply, data = mavlink2.MAV_FTP_OPCODE_NAK, [mavlink2.MAV_FTP_ERR_FILENOTFOUND]
        else:
            reply, data = mavlink2.MAV_FTP_OPCODE_NAK, [mavlink2.MAV_FTP_ERR_UNKNOWNCOMMAND]
        seq = (msg.payload[0] | msg.payload[1] << 8) + 1 & 0xFFFF
        # the header: seq (the request's + 1), session, opcode, size, req_opcode, burst, padding, offset
        payload = [seq & 0xFF, seq >> 8, msg.payload[2], reply, len(data), opcode, 0, 0, 0, 0, 0, 0, *data]
        return [mavlink2.MAVLink_file_transfer_protocol_message(
            0, msg.get_srcSystem(), msg.get_srcComponent(), payload + [0] * (251 - len(payload)))]

    def _ack(self, command: int, result: int):
        return mavlink2.MAVLink_command_ack_message(command, result)

    def _command(self, msg, stream: GcsStream, now_s: float) -> list:
        cmd = msg.command
        if cmd == MAV_CMD_RESET:
            self.reset()
            return [self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED), *bundle.state_bundle(self.state())]
        if cmd == mavlink2.MAV_CMD_INJECT_FAILURE:
            return self.faults.inject(msg, stream)
        if cmd == MAV_CMD_REPORT_DROPS:
            lines = [f"DROP {reason} {n}" for reason, n in sorted(self.drops.items())]
            return [self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED),
                    *(self.statustext(t, mavlink2.MAV_SEVERITY_INFO) for t in lines or ["DROP none 0"])]
        if cmd == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = (0 <= msg.param1 < 2 ** 24 and -1 <= msg.param2 <= MAX_INTERVAL_US  # NaN and inf fail here
                  and stream.set_interval_us(int(msg.param1), msg.param2, now_s))
            return [self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_DENIED)]
        if cmd in (mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msgid = (mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION if cmd != mavlink2.MAV_CMD_REQUEST_MESSAGE
                     else int(msg.param1) if msg.param1 == msg.param1 and 0 <= msg.param1 < 2 ** 24 else -1)
            reply = self.message(msgid)
            if reply is None:
                return [self._ack(cmd, mavlink2.MAV_RESULT_DENIED)]
            return [self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED), reply]
        return [self._ack(cmd, mavlink2.MAV_RESULT_UNSUPPORTED)]


def _within_limit(state) -> list[bool]:
    """For a batch's state ((n,) arrays): each vehicle's sum of |x| < STATE_LIMIT, as `_settle`
    computes it (the same additions in the same order: the same verdict, False for NaN and inf)."""
    total = np.abs(state[0])
    for x in state[1:]:
        total = total + np.abs(x)
    return (total < STATE_LIMIT).tolist()
