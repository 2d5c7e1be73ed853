"""The UDP link: one socket, its peers, the lock-step driver rule, heartbeats, streams, free-run.

A peer is a (host, port) that sent a valid message. Every HEARTBEAT and HIL_ACTUATOR_CONTROLS is
answered with the state bundle (one datagram); the driver gets the bundle of every step, every
other peer (an observer) gets its ground-station stream instead. Everything else goes to the core;
the PARAM_VALUE of an accepted PARAM_SET goes to every peer, and a reset is announced to the others
with a STATUSTEXT (NOTICE) `reset to t=0 by HOST:PORT`.

Two clients on one vehicle (docs/sitl.md, "Two clients on one vehicle"): while the driver is alive
(sitl.lockstep: it stepped or reset within the last --driver-lapse-s seconds), another peer's step
or reset (COMMAND_ACK DENIED) is refused with `rejected: HOST:PORT sysid N drives`, and the driver
is told `refused reset|step by HOST:PORT sysid N` (NOTICE). MAV_CMD_RELEASE gives the vehicle up.
Every accepted PARAM_SET is a claim of its sender (sitl.param_claims); MAV_CMD_RESTORE_PARAMS
drops the sender's claims and sets back those on top.
The loop sleeps in select() until a datagram or the next wall-clock deadline (heartbeat, stream,
free-run step), never longer than sitl.datagrams.MAX_WAIT_S (so that a signal is handled at once).

What a peer may cost (docs/sitl.md, "Limits and trust"): a datagram longer than MAX_DATAGRAM_IN is
dropped whole, at most MAX_MESSAGES_PER_DATAGRAM messages of one datagram are handled, and the
answers to one datagram are at most ANSWER_BYTES_PER_DATAGRAM bytes and, per peer, at most
PEER_ANSWER_BYTES_PER_S a second; the driver's lock-step bundles are not counted. An observer is
read at most PEER_DATAGRAMS_PER_S datagrams a second, and its stream sends at most
STREAM_MESSAGES_PER_S messages a second. What is cut is counted in core.drops.
"""
from __future__ import annotations

import logging
import math
import socket
import struct
import time
from dataclasses import dataclass, field
from functools import partial

from pymavlink.dialects.v20 import common as mavlink2

from wire import params as wire_params
from wire.commands import MAV_CMD_RELEASE, MAV_CMD_RESET, MAV_CMD_RESTORE_PARAMS

from . import datagrams
from .budget import TokenBucket
from .core import VehicleCore
from .gcs_stream import GcsStream
from .lockstep import DRIVER_LAPSE_S, STEP, LockStep, Verdict
from .mavio import Decoder, Encoder
from .param_claims import ParamClaims

log = logging.getLogger("sitl")

HEARTBEAT_PERIOD_S = 1.0
PEER_TIMEOUT_S = 10.0
"""A peer silent this long is forgotten (no more heartbeats or streams); the driver keeps its role."""
MAX_PEERS = 32
DATAGRAM_PAYLOAD = 1400
"""Replies longer than this (a parameter list) are split over several datagrams."""
MAX_DATAGRAM_IN = 8192
"""Bytes of one datagram at most (a MAVLink frame is at most 280); a longer one is dropped whole."""
MAX_MESSAGES_PER_DATAGRAM = 32
"""Messages of one datagram handled at most; the rest are dropped ('datagram_message_cap')."""
ANSWER_BYTES_PER_DATAGRAM = 8192
"""Bytes sent in answer to one datagram at most (a whole parameter list is about 3 kB)."""
PEER_ANSWER_BYTES_PER_S = 32768
"""Bytes a peer may be sent in answers per second of wall time (and at once), bundles of the
driver's steps aside; past it, answers are dropped ('answer_budget')."""
STREAM_MESSAGES_PER_S = 100
"""Ground-station stream messages one observer is sent per second at most ('stream_budget')."""
PEER_DATAGRAMS_PER_S = 50
"""Datagrams of one known peer other than the driver read per second at most (twice that at
once); the rest are dropped before they are parsed ('peer_rate'), so that observers cannot starve
the driver (a handled datagram costs about 50 us, a dropped one a few)."""
FREE_RUN_MAX_STEPS = 20
"""Free-run frames integrated in one turn at most; a loop that falls further behind drops time."""
DEFAULT_SPIN_S = 300e-6
"""After a datagram, poll the socket this long before sleeping in select(): a lock-step driver's
next command usually comes within it, and the CPU stays warm (waking from idle made the next frame
2-3x slower on the 2-vCPU machine of the benchmark). A vanished driver costs at most this much."""


@dataclass
class Peer:
    addr: tuple
    stream: GcsStream
    last_seen_s: float
    next_heartbeat_s: float = 0.0
    announced: bool = False
    """The `announce_to` peer: served before it speaks, never forgotten nor evicted."""
    sysid: int = 0
    """The MAVLink system id of its last message (named in the refusals)."""
    answers: TokenBucket = field(init=False)
    """Answer bytes left to this peer (PEER_ANSWER_BYTES_PER_S)."""
    streamed: TokenBucket = field(init=False)
    """Stream messages left to this peer (STREAM_MESSAGES_PER_S)."""
    heard: TokenBucket = field(init=False)
    """Datagrams of this peer still read (PEER_DATAGRAMS_PER_S; not for the driver)."""
    answer: object = None
    """Its lock-step answer once its frame is done (the link's bound `_stepped` for its address, made
    once: a fleet member's world calls it every frame)."""

    def __post_init__(self):
        self.heard = TokenBucket(PEER_DATAGRAMS_PER_S, 2 * PEER_DATAGRAMS_PER_S, self.last_seen_s)
        self.answers = TokenBucket(PEER_ANSWER_BYTES_PER_S, PEER_ANSWER_BYTES_PER_S, self.last_seen_s)
        self.streamed = TokenBucket(STREAM_MESSAGES_PER_S, STREAM_MESSAGES_PER_S, self.last_seen_s)


class Stop(BaseException):
    """Raised from the SIGINT/SIGTERM handler to leave the loop; a BaseException, so that the
    per-message safety net (`except Exception`) lets it through."""


class UdpLink:
    def __init__(self, core: VehicleCore, sock: socket.socket, signing_key: bytes | None = None, tlog=None,
                 realtime: float | None = None, clock=time.monotonic, spin_s: float = DEFAULT_SPIN_S,
                 announce_to: tuple[str, int] | None = None, driver_lapse_s: float = DRIVER_LAPSE_S):
        """announce_to: an address (a ground station's usual port) served as a peer from the start,
        whether or not it ever speaks (heartbeats and its ground-station stream); driver_lapse_s:
        seconds without a step or reset after which the driver's role lapses (sitl.lockstep)."""
        self.core = core
        self.sock = sock
        sock.setblocking(False)
        self.decoder = Decoder(signing_key, drops=core.drops)
        self.encoder = Encoder(core.sysid, core.compid, signing_key)
        self.tlog = tlog
        self.realtime = realtime
        self.clock = clock
        self.lockstep = LockStep(driver_lapse_s, clock)
        self.claims = ParamClaims()
        self.late_ok = False
        """A fleet's interactive world (sitl.world) sets it: the driver's late controls are taken."""
        core.reset_listeners.append(self._on_reset)
        core.alert_listeners.append(self._broadcast)
        self.peers: dict[tuple, Peer] = {}
        self.stats = {"steps": 0, "resends": 0, "rejected": 0}
        self._next_free_step_s: float | None = None
        self.duty_due_s = 0.0
        """Wall time (the link's clock) from which a duty is due: `duties_if_due` acts from then on."""
        self.spin_s = spin_s
        self._spin_until_s = -math.inf
        self._answer_left = math.inf
        """Bytes still allowed in answer to the datagram being handled."""
        self._answering: Peer | None = None
        """The peer whose datagram is being handled (its answer budget is charged)."""
        if announce_to is not None:
            now_s = clock()
            self.peers[announce_to] = Peer(announce_to, GcsStream(now_s), now_s, now_s, announced=True,
                                           answer=partial(self._stepped, announce_to))

    # --- loop --------------------------------------------------------------------------------------

    def serve_forever(self) -> None:
        while True:
            self.turn(self._timeout())

    def turn(self, timeout_s: float | None) -> None:
        """Wait up to timeout_s (at most datagrams.MAX_WAIT_S) for datagrams, handle a burst of them
        (datagrams.pump), then the periodic duties if one is due."""
        spinning = self.clock() < self._spin_until_s
        readable, _ = datagrams.wait([self.sock], 0.0 if spinning else timeout_s)
        if readable:
            self.read()
            self._spin_until_s = self.clock() + self.spin_s
        self.duties_if_due(self.clock())

    def read(self) -> None:
        """Handle a burst of the datagrams waiting on the socket (datagrams.pump)."""
        datagrams.pump(self.sock, lambda data, addr: self.on_datagram(data, addr, self.clock()), self.core.drops)

    def read_one(self) -> None:
        """Handle the next datagram waiting on the socket, if any: a fleet's loop, which waits on
        many sockets, reads one per readiness and the rest after its next wait (datagrams.receive,
        written out: a fleet member's every frame comes this way)."""
        try:
            data, addr = self.sock.recvfrom(datagrams.MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.core.drops["recv_error"] += 1
            return
        self.on_datagram(data, addr, self.clock())

    def duties_if_due(self, now_s: float) -> None:
        """The wall-clock duties (heartbeats, streams, peer expiry, free-run) if one is due."""
        if now_s >= self.duty_due_s:
            self._duties(now_s)
            self.duty_due_s = self._next_deadline_s()

    def _timeout(self) -> float | None:
        """Seconds until the next duty, None if there is none (sleep until a datagram, or at most
        datagrams.MAX_WAIT_S)."""
        if self.duty_due_s == math.inf:
            return None
        return max(0.0, self.duty_due_s - self.clock())

    def _next_deadline_s(self) -> float:
        """The earliest heartbeat, stream message, peer expiry or free-run step (inf if none)."""
        driver = self.lockstep.driver
        deadlines = [p.next_heartbeat_s for p in self.peers.values()]
        deadlines += [d for p in self.peers.values() if p.addr != driver
                      for d in (p.stream.next_due_s(), None if p.announced else p.last_seen_s + PEER_TIMEOUT_S)
                      if d is not None]
        if self._free_running():
            deadlines.append(self._next_free_step_s or 0.0)
        return min(deadlines, default=math.inf)

    def _duties_now(self) -> None:
        """Something changed the schedule (a new peer, a stream request, a reset)."""
        self.duty_due_s = 0.0

    # --- input -------------------------------------------------------------------------------------

    def on_datagram(self, data: bytes, addr, now_s: float) -> None:
        drops = self.core.drops
        if len(data) > MAX_DATAGRAM_IN:
            drops["oversize_datagram"] += 1
            return
        if addr == self.lockstep.driver and self.tlog is None and (controls := self.decoder.controls(data)):
            self._driver_controls(addr, controls, now_s)
            return
        known = self.peers.get(addr)
        if known is not None and addr != self.lockstep.driver and not known.heard.take(1, now_s):
            drops["peer_rate"] += 1
            return
        msgs = self.decoder.decode(data)
        if len(msgs) > MAX_MESSAGES_PER_DATAGRAM:
            drops["datagram_message_cap"] += len(msgs) - MAX_MESSAGES_PER_DATAGRAM
            del msgs[MAX_MESSAGES_PER_DATAGRAM:]
        self._answer_left = ANSWER_BYTES_PER_DATAGRAM
        try:
            for msg in msgs:
                if self.tlog:
                    self.tlog.write(bytes(msg.get_msgbuf()), foreign=addr != self.lockstep.driver)
                if not self.core.accepts(msg):
                    continue
                peer = self._answering = self._peer(addr, now_s)
                peer.sysid = msg.get_srcSystem()
                try:
                    self.on_message(msg, peer, now_s)
                except Exception:  # a bug on one message must not take the vehicle down
                    log.exception("internal error on %s", msg.get_type())
                    drops["internal_error"] += 1
        finally:
            self._answer_left, self._answering = math.inf, None

    def _driver_controls(self, addr, controls: tuple, now_s: float) -> None:
        """The lock-step hot path: the driver's datagram of one unsigned HIL_ACTUATOR_CONTROLS
        (mavio.Decoder.controls), no tlog: what `on_datagram` does with it, without building the
        message (its answer charged as any)."""
        peer = self.peers.get(addr) or self._peer(addr, now_s)
        peer.last_seen_s = now_s
        self._answering = peer
        time_usec, values, peer.sysid = controls
        self._answer_left = ANSWER_BYTES_PER_DATAGRAM
        try:
            self._on_controls(peer, time_usec, values)
        except Exception:  # a bug on one message must not take the vehicle down
            log.exception("internal error on HIL_ACTUATOR_CONTROLS")
            self.core.drops["internal_error"] += 1
        finally:
            self._answer_left, self._answering = math.inf, None

    def _peer(self, addr, now_s: float) -> Peer:
        peer = self.peers.get(addr)
        if peer is None:
            if len(self.peers) >= MAX_PEERS:
                oldest = min((p for p in self.peers.values() if p.addr != self.lockstep.driver and not p.announced),
                             key=lambda p: p.last_seen_s)
                del self.peers[oldest.addr]
                self.core.drops["peer_evicted"] += 1
            peer = Peer(addr, GcsStream(now_s), now_s, next_heartbeat_s=now_s, answer=partial(self._stepped, addr))
            self.peers[addr] = peer
            self._duties_now()
            log.info("peer %s:%d known", *addr[:2])
        peer.last_seen_s = now_s
        return peer

    def on_message(self, msg, peer: Peer, now_s: float) -> None:
        mid = msg.get_msgId()
        core = self.core
        if mid == mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
            self._on_controls(peer, msg.time_usec, msg.controls)
        elif mid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            self.send(peer.addr, core.bundle())
        elif mid == mavlink2.MAVLINK_MSG_ID_PARAM_SET:
            spec = wire_params.BY_NAME.get(msg.param_id)
            before = None if spec is None else wire_params.value_of(core.requested, spec)
            accepted, replies = core.set_param(msg)
            if accepted:
                self.claims.changed(msg.param_id, peer.addr, before)
            for addr in list(self.peers) if accepted else [peer.addr]:
                self.send(addr, replies)
        elif mid == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG and msg.command == MAV_CMD_RESET:
            driver = self.lockstep.holder(peer.addr)
            if driver is not None:
                denied = mavlink2.MAVLink_command_ack_message(MAV_CMD_RESET, mavlink2.MAV_RESULT_DENIED)
                self.send(peer.addr, [core.statustext(self._refused(peer, driver, "reset"), kind="rejected"), denied])
                return
            self.send(peer.addr, core.handle(msg, peer.stream, now_s))
            if self.realtime is None:   # free-running, a reset frees the vehicle: it free-runs again
                self.lockstep.claim(peer.addr)
            notice = [core.statustext(f"reset to t=0 by {peer.addr[0]}:{peer.addr[1]}", mavlink2.MAV_SEVERITY_NOTICE,
                                      kind=None)]
            for addr in self.peers:
                if addr != peer.addr:
                    self.send(addr, notice)
        elif mid == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG and msg.command == MAV_CMD_RELEASE:
            self.lockstep.release(peer.addr)
            self.send(peer.addr, [mavlink2.MAVLink_command_ack_message(MAV_CMD_RELEASE, mavlink2.MAV_RESULT_ACCEPTED)])
        elif mid == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG and msg.command == MAV_CMD_RESTORE_PARAMS:
            self._restore_params(peer)
        else:
            replies = core.handle(msg, peer.stream, now_s)
            self._duties_now()
            if replies:
                self.send(peer.addr, replies)

    def _on_controls(self, peer: Peer, time_usec: int, controls: list) -> None:
        """HIL_ACTUATOR_CONTROLS: the lock-step rule (sitl.lockstep) steps, resends or refuses."""
        core = self.core
        d = self.lockstep.judge(peer.addr, time_usec, controls[:core.rotors], core.t_us, core.t_prev_us)
        if d.verdict is Verdict.REJECT and self.late_ok and self._late(peer.addr, time_usec, controls):
            d = STEP
        if d.verdict is Verdict.STEP:
            core.submit(core.volts_from_controls(controls), peer.answer)
        elif d.verdict is Verdict.RESEND:
            self.stats["resends"] += 1
            self._send_bundle(peer.addr)
        else:
            self.stats["rejected"] += 1
            core.drops["rejected_controls"] += 1
            reason = d.reason if d.by is None else self._refused(peer, d.by, "step")
            self.send(peer.addr, [core.statustext(reason, kind="rejected"), *core.bundle()])

    def _name(self, addr) -> str:
        """HOST:PORT sysid N of a peer (without the system id if it is not known)."""
        peer = self.peers.get(addr)
        return f"{addr[0]}:{addr[1]}" + ("" if peer is None else f" sysid {peer.sysid}")

    def _refused(self, peer: Peer, driver, what: str) -> str:
        """Tell the live driver that `peer` tried to `what` (reset, step); the refusal's text."""
        self.core.drops[f"refused_{what}"] += 1
        self.send(driver, [self.core.statustext(f"refused {what} by {self._name(peer.addr)}",
                                                mavlink2.MAV_SEVERITY_NOTICE, kind=None)])
        return f"rejected: {self._name(driver)} drives"

    def _restore_params(self, peer: Peer) -> None:
        """MAV_CMD_RESTORE_PARAMS: peer's claims dropped, those on top set back (their PARAM_VALUE to
        every peer), the others named to it (STATUSTEXT INFO `NAME stays: changed since by
        another`); ACK FAILED after the refusal's STATUSTEXT if a value is refused now."""
        core = self.core
        result = mavlink2.MAV_RESULT_ACCEPTED
        back, left = self.claims.restore(peer.addr)
        for name in left:
            self.send(peer.addr, [core.statustext(f"{name} stays: changed since by another", mavlink2.MAV_SEVERITY_INFO,
                                                  kind=None)])
        for name, value in back:
            msg = mavlink2.MAVLink_param_set_message(core.sysid, 0, name.encode(), value, mavlink2.MAV_PARAM_TYPE_REAL32)
            accepted, replies = core.set_param(msg)
            for addr in list(self.peers) if accepted else [peer.addr]:
                self.send(addr, replies)
            if not accepted:
                result = mavlink2.MAV_RESULT_FAILED
        self.send(peer.addr, [mavlink2.MAVLink_command_ack_message(MAV_CMD_RESTORE_PARAMS, result)])

    def _stepped(self, addr) -> None:
        """The driver's frame is done: its answer, the bundle of t_(k+1)."""
        self.stats["steps"] += 1
        self._send_bundle(addr)

    def _late(self, addr, time_usec: int, controls: list) -> bool:
        """With late_ok: controls for a frame the world has already stepped without them
        (time_usec < t_k, the controls finite), from the driver or, while there is none, from the
        peer that becomes it, are taken for the next frame."""
        core = self.core
        if (self.lockstep.driver not in (None, addr) or time_usec >= core.t_us
                or not all(map(math.isfinite, controls[:core.rotors]))):
            return False
        self.lockstep.driver = addr
        return True

    def _on_reset(self) -> None:
        self.lockstep.reset()
        self._next_free_step_s = None
        self._duties_now()

    # --- output ------------------------------------------------------------------------------------

    def _broadcast(self, msg) -> None:
        """A message for every peer (the core's alerts: the vehicle held)."""
        for addr in list(self.peers):
            self.send(addr, [msg], answer=False)

    def _send_bundle(self, addr) -> None:
        """The state bundle of t_k, the lock-step answer (not charged), in one datagram."""
        if self.tlog:
            self.send(addr, self.core.bundle(), answer=False)
            return
        try:   # `_sendto`, written out: a fleet member's every frame
            self.sock.sendto(self.encoder.encode_all(self.core.bundle()), addr)
        except OSError:
            self.core.drops["send_error"] += 1

    def send(self, addr, msgs, answer: bool = True) -> None:
        """Pack `msgs` and send them to addr, as few datagrams as DATAGRAM_PAYLOAD allows. An answer
        (while a datagram is handled) is charged to that datagram's and its sender's budgets; what
        does not fit is dropped. A message that cannot be packed is dropped ('unpackable')."""
        datagram = b""
        charge = answer and self._answering is not None
        for m in msgs:
            try:
                frame = self.encoder.encode(m)
            except (struct.error, OverflowError, ValueError, TypeError):
                self.core.drops["unpackable"] += 1
                continue
            if charge:
                if len(frame) > self._answer_left or not self._answering.answers.take(len(frame), self.clock()):
                    self.core.drops["answer_budget"] += 1
                    continue
                self._answer_left -= len(frame)
            if self.tlog:
                self.tlog.write(frame)
            if datagram and len(datagram) + len(frame) > DATAGRAM_PAYLOAD:
                self._sendto(datagram, addr)
                datagram = b""
            datagram += frame
        if datagram:
            self._sendto(datagram, addr)

    def _sendto(self, datagram: bytes, addr) -> None:
        try:
            self.sock.sendto(datagram, addr)
        except OSError:
            self.core.drops["send_error"] += 1

    # --- wall-clock duties -------------------------------------------------------------------------

    def _free_running(self) -> bool:
        return self.realtime is not None and self.lockstep.driver is None

    def _duties(self, now_s: float) -> None:
        core = self.core
        if self._free_running():
            self._free_run(now_s)
        for peer in list(self.peers.values()):
            if now_s - peer.last_seen_s >= PEER_TIMEOUT_S and peer.addr != self.lockstep.driver and not peer.announced:
                del self.peers[peer.addr]
                log.info("peer %s:%d forgotten", *peer.addr[:2])
                continue
            out = []
            if now_s >= peer.next_heartbeat_s:
                out.append(core.heartbeat(self.lockstep.driver is not None or self._free_running()))
                nxt = peer.next_heartbeat_s + HEARTBEAT_PERIOD_S
                peer.next_heartbeat_s = nxt if nxt > now_s else now_s + HEARTBEAT_PERIOD_S
            if peer.addr != self.lockstep.driver:
                for m in core.stream_messages(peer.stream, now_s):
                    if peer.streamed.take(1, now_s):
                        out.append(m)
                    else:
                        core.drops["stream_budget"] += 1
            if out:
                self.send(peer.addr, out)

    def _free_run(self, now_s: float) -> None:
        """Advance at `realtime` times wall-clock speed, holding the last voltages."""
        period_s = self.core.sim.params.integration.dt_s / self.realtime
        if self._next_free_step_s is None:
            self._next_free_step_s = now_s + period_s
            return
        n = 0
        while self._next_free_step_s <= now_s and n < FREE_RUN_MAX_STEPS:
            self.core.step(self.core.sim.volts_v)
            self._next_free_step_s += period_s
            n += 1
        if self._next_free_step_s <= now_s:
            self._next_free_step_s = now_s + period_s
