"""The UDP link: one socket, its peers, the lock-step driver rule, heartbeats, streams, free-run.

A peer is a (host, port) that sent a valid message. Every HEARTBEAT and HIL_ACTUATOR_CONTROLS is
answered with the state bundle (one datagram); the driver gets the bundle of every step, every
other peer (an observer) gets its ground-station stream instead. Everything else goes to the core;
the PARAM_VALUE of an accepted PARAM_SET goes to every peer, and a reset is announced to the others
with a STATUSTEXT (NOTICE) `reset to t=0 by HOST:PORT`.
The loop sleeps in select() until a datagram or the next wall-clock deadline (heartbeat, stream,
free-run step): with no peers and no free-run it waits without any timeout.
"""
from __future__ import annotations

import logging
import math
import select
import socket
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from .core import MAV_CMD_USER_1, VehicleCore
from .gcs_stream import GcsStream
from .lockstep import LockStep, Verdict
from .mavio import Decoder, Encoder

log = logging.getLogger("sitl")

HEARTBEAT_PERIOD_S = 1.0
PEER_TIMEOUT_S = 10.0
"""A peer silent this long is forgotten (no more heartbeats or streams); the driver keeps its role."""
MAX_PEERS = 32
MAX_DATAGRAM = 65535
DATAGRAM_PAYLOAD = 1400
"""Replies longer than this (a parameter list) are split over several datagrams."""
BURST = 64
"""Datagrams read in one turn before the wall-clock duties are looked at again."""
FREE_RUN_MAX_STEPS = 20
DEFAULT_SPIN_S = 300e-6
"""After a datagram, poll the socket this long before sleeping in select(): a lock-step driver's
next command usually comes within it, and the CPU stays warm (waking from idle made the next frame
2-3x slower on the 2-vCPU machine of the benchmark). A vanished driver costs at most this much."""
"""Free-run frames integrated in one turn at most; a loop that falls further behind drops time."""


@dataclass
class Peer:
    addr: tuple
    stream: GcsStream
    last_seen_s: float
    next_heartbeat_s: float = 0.0
    announced: bool = False
    """The `announce_to` peer: served before it speaks, never forgotten nor evicted."""


class Stop(BaseException):
    """Raised from the SIGINT/SIGTERM handler to leave the loop; a BaseException, so that the
    per-message safety net (`except Exception`) lets it through."""


class UdpLink:
    def __init__(self, core: VehicleCore, sock: socket.socket, signing_key: bytes | None = None, tlog=None,
                 realtime: float | None = None, clock=time.monotonic, spin_s: float = DEFAULT_SPIN_S,
                 announce_to: tuple[str, int] | None = None):
        """announce_to: an address (a ground station's usual port) served as a peer from the start,
        whether or not it ever speaks (heartbeats and its ground-station stream)."""
        self.core = core
        self.sock = sock
        sock.setblocking(False)
        self.decoder = Decoder(signing_key, drops=core.drops)
        self.encoder = Encoder(core.sysid, core.compid, signing_key)
        self.tlog = tlog
        self.realtime = realtime
        self.clock = clock
        self.lockstep = LockStep()
        core.reset_listeners.append(self._on_reset)
        self.peers: dict[tuple, Peer] = {}
        self.stats = {"steps": 0, "resends": 0, "rejected": 0}
        self._next_free_step_s: float | None = None
        self._duty_due_s = 0.0
        self.spin_s = spin_s
        self._spin_until_s = -math.inf
        if announce_to is not None:
            now_s = clock()
            self.peers[announce_to] = Peer(announce_to, GcsStream(now_s), now_s, now_s, announced=True)

    # --- loop --------------------------------------------------------------------------------------

    def serve_forever(self) -> None:
        while True:
            self.turn(self._timeout())

    def turn(self, timeout_s: float | None) -> None:
        """Wait up to timeout_s for datagrams, handle at most BURST of them, then the periodic
        duties if one is due."""
        spinning = self.clock() < self._spin_until_s
        readable, _, _ = select.select([self.sock], [], [], 0.0 if spinning else timeout_s)
        if readable:
            for _ in range(BURST):
                try:
                    data, addr = self.sock.recvfrom(MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self.core.drops["recv_error"] += 1
                    break
                self.on_datagram(data, addr, self.clock())
            self._spin_until_s = self.clock() + self.spin_s
        now = self.clock()
        if now >= self._duty_due_s:
            self._duties(now)
            self._duty_due_s = self._next_deadline_s()

    def _timeout(self) -> float | None:
        """Seconds until the next duty, None if there is none (sleep until a datagram)."""
        if self._duty_due_s == math.inf:
            return None
        return max(0.0, self._duty_due_s - self.clock())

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
        self._duty_due_s = 0.0

    # --- input -------------------------------------------------------------------------------------

    def on_datagram(self, data: bytes, addr, now_s: float) -> None:
        for msg in self.decoder.decode(data):
            if self.tlog:
                self.tlog.write(bytes(msg.get_msgbuf()))
            if not self.core.accepts(msg):
                continue
            peer = self._peer(addr, now_s)
            try:
                self.on_message(msg, peer, now_s)
            except Exception:  # a bug on one message must not take the vehicle down
                log.exception("internal error on %s", msg.get_type())
                self.core.drops["internal_error"] += 1

    def _peer(self, addr, now_s: float) -> Peer:
        peer = self.peers.get(addr)
        if peer is None:
            if len(self.peers) >= MAX_PEERS:
                oldest = min((p for p in self.peers.values() if p.addr != self.lockstep.driver and not p.announced),
                             key=lambda p: p.last_seen_s)
                del self.peers[oldest.addr]
                self.core.drops["peer_evicted"] += 1
            peer = Peer(addr, GcsStream(now_s), now_s, next_heartbeat_s=now_s)
            self.peers[addr] = peer
            self._duties_now()
            log.info("peer %s:%d known", *addr[:2])
        peer.last_seen_s = now_s
        return peer

    def on_message(self, msg, peer: Peer, now_s: float) -> None:
        mid = msg.id
        core = self.core
        if mid == mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
            d = self.lockstep.judge(peer.addr, msg.time_usec, msg.controls, core.t_us, core.t_prev_us)
            if d.verdict is Verdict.STEP:
                core.step(core.volts_from_controls(msg.controls))
                self.stats["steps"] += 1
                self.send(peer.addr, core.bundle())
            elif d.verdict is Verdict.RESEND:
                self.stats["resends"] += 1
                self.send(peer.addr, core.bundle())
            else:
                self.stats["rejected"] += 1
                core.drops["rejected_controls"] += 1
                self.send(peer.addr, [core.statustext(d.reason, kind="rejected"), *core.bundle()])
        elif mid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            self.send(peer.addr, core.bundle())
        elif mid == mavlink2.MAVLINK_MSG_ID_PARAM_SET:
            accepted, replies = core.set_param(msg)
            for addr in list(self.peers) if accepted else [peer.addr]:
                self.send(addr, replies)
        elif mid == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG and msg.command == MAV_CMD_USER_1:
            self.send(peer.addr, core.handle(msg, peer.stream, now_s))
            notice = [core.statustext(f"reset to t=0 by {peer.addr[0]}:{peer.addr[1]}", mavlink2.MAV_SEVERITY_NOTICE,
                                      kind=None)]
            for addr in self.peers:
                if addr != peer.addr:
                    self.send(addr, notice)
        else:
            replies = core.handle(msg, peer.stream, now_s)
            self._duties_now()
            if replies:
                self.send(peer.addr, replies)

    def _on_reset(self) -> None:
        self.lockstep.reset()
        self._next_free_step_s = None
        self._duties_now()

    # --- output ------------------------------------------------------------------------------------

    def send(self, addr, msgs) -> None:
        """Pack `msgs` and send them to addr, as few datagrams as DATAGRAM_PAYLOAD allows."""
        datagram = b""
        for m in msgs:
            frame = self.encoder.encode(m)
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
                out += core.stream_messages(peer.stream, now_s)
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
