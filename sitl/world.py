"""One world of many vehicles: one clock, the order in which its members step, and what they do
to each other (docs/fleet.md).

A member is a vehicle core (`MemberCore`, a sitl.core.VehicleCore) served by its own profile's
link, exactly as alone. The links ask for frames as alone (`core.step`, `core.submit`); the world
decides when each is integrated. Its time is in integer microseconds: a member's world time is
the world time of its last start (spawn or reset) plus its own t_k, so that a reset or a late
spawn never moves the world back. Members step in the order of their frames' END times: the
frames that end earliest are integrated together, then the next (one rate or mixed rates, udp
frames beside PX4's 4 ms and ArduPilot's 1/SIM_RATE_HZ); ties in spawn order.

Strict (the default): the world's time moves to the next frames' end (a tick: `now_us`, the tick
listeners) only once each of them has its command and is integrated, so that the same commands
give the same bits whatever the machine's load. Where members do not act on each other (no
interactions), the frames whose commands are in are integrated at each `advance` (the fleet's
loop calls it after each burst of datagrams) and answered, while the others' are still coming:
together on the batch core when `batch_min` or more came at once, else one by one. No member's
frame depends on another's, so this changes no bit; a driver never waits for the slowest to be
answered, and a client that drives its members in groups has the first group's answers while
the world integrates the next (a member is still never more than one frame ahead: its next
frame waits for the tick). With interactions the frames of a tick wait for all their commands.
Interactive (`realtime` X): a frame is integrated when the wall clock, at X times real time,
reaches its end; a member that has no command for it holds its last voltages (a missed tick,
counted); a member driven before and silent for `straggler_s` of wall time is frozen (not stepped,
its state held, its driver's next command thaws it at the world's time), and removed after twice
that. Members that were never driven free-run (as `--realtime` alone).

Between members (vehicle.interactions, opt-in): before each group of frames, contacts and rotor
downwash from every member's latest state (a zero-order hold across rates); a contact's impulse
acts on each of the two members at its next frame, downwash air for a member's frames until the
next group. `advance` runs in one thread (the fleet's loop); other threads (autopilot members'
links) only `step_blocking`, which waits until their frame is done.
"""
from __future__ import annotations

import logging
import operator
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from vehicle import frames
from vehicle import interactions as physics

from .core import VehicleCore
from .datagrams import Cancelled

log = logging.getLogger("sitl.world")

BLOCK_POLL_S = 0.2
"""A member thread waiting for its frame looks this often whether it was despawned or stopped."""
BATCH_MIN = 32
"""Frames integrated at once (that end together and whose commands are in) go on the batch core
(vehicle.Simulation.step_together, the same bits) from this many on, one by one below: where the
batch's gathering costs more than it saves (bench/fleet_core.py measures the crossing)."""
MAX_FRAMES_PER_ADVANCE = 100000
"""Frames one `advance` integrates at most (interactive mode catching up after a stall)."""
_END_US = operator.attrgetter("end_us")


@dataclass(eq=False)
class Member:
    core: "MemberCore"
    vehicle_id: str
    offset_ned_m: tuple[float, float, float]
    """Its home's offset from the world origin (m, NED): world position = offset + local position."""
    index: int
    """Spawn order: ties are broken by it."""
    epoch_us: int = 0
    """World time of the member's t = 0 (its spawn or last reset)."""
    pending: tuple | None = None
    """The voltages of its next frame, once its link has them."""
    then: object = None
    """Called once its next frame is done (the link's answer)."""
    driven: bool = False
    """A command came since it spawned (interactive mode: only driven members miss ticks)."""
    heard_s: float = 0.0
    """Wall time of its last command."""
    missed: int = 0
    """Frames integrated without a command for them (interactive mode), since it spawned."""
    frozen: bool = False
    due: bool = False
    """Strict: its frame is among those that end next."""
    cancelled: bool = False
    dv_ned: np.ndarray | None = None
    """Velocity change (m/s, NED) of contacts, applied at its next frame."""
    air_ned: tuple = (0.0, 0.0, 0.0)
    """Downwash air velocity (m/s, NED) it feels from the others."""

    @property
    def world_us(self) -> int:
        """World time of its state t_k."""
        return self.epoch_us + self.core.t_us

    end_us: int = 0
    """World time at the end of its next frame (`timed` keeps it)."""

    def timed(self) -> None:
        """After a frame, a reset or a spawn: the end of its next frame."""
        self.end_us = self.epoch_us + _next_end_us(self.core.sim)


def _next_end_us(sim) -> int:
    """The end of a simulation's next frame, us of its own time (t_(k+1))."""
    return round((sim.k + 1) * sim.params.integration.dt_s * 1e6)


class MemberCore(VehicleCore):
    """A VehicleCore whose frames its world schedules: `submit` (the udp link, in the world's
    thread) returns at once and calls back; `step` (the autopilot links, in their own threads)
    blocks until the frame is done; `reset` restarts the member at the world's time."""

    world: "World"
    member: Member

    def submit(self, volts_v, then) -> None:
        self.world.submit(self.member, volts_v, then)

    def step(self, volts_v) -> None:
        self.world.step_blocking(self.member, volts_v)

    def integrate(self, volts_v) -> None:
        """The frame itself (VehicleCore.step), called by the world."""
        VehicleCore.step(self, volts_v)

    def reset(self) -> None:
        with self.world.lock:   # not integrated meanwhile (interactive: held frames)
            self.world.restart(self.member)
            VehicleCore.reset(self)
            self.world.restarted(self.member)


@dataclass
class WorldReport:
    """What `advance` did: frames integrated, contacts, members frozen and removed."""
    frames: int = 0
    contacts: list = field(default_factory=list)
    frozen: list = field(default_factory=list)
    removed: list = field(default_factory=list)


class World:
    def __init__(self, interactions=None, realtime: float | None = None, straggler_s: float = 2.0, clock=None,
                 batch_min: int = BATCH_MIN):
        """interactions: vehicle.interactions.InteractionParams, or None for none; realtime: None
        for the strict clock, else the interactive clock's speed (times wall-clock speed);
        batch_min: frames ending together are integrated on the batch core from this many on."""
        self.interactions = interactions if interactions is not None and (
            interactions.collisions or interactions.downwash) else None
        self.realtime = realtime
        self.straggler_s = straggler_s
        self.clock = clock or time.monotonic
        self.members: list[Member] = []
        self.now_us = 0
        """World time of the last frames integrated (0 before any)."""
        self.lock = threading.RLock()
        self.wake = None
        """Called (from any thread) when a command came that `advance` may act on."""
        self.tick_listeners: list = []
        """f(world) after each group of frames, in the world's thread (the fleet's telemetry)."""
        self._spawned = 0
        self._origin = None
        """(wall s, world us) of the interactive clock."""
        self._due: list[Member] = []
        """Strict: the members whose frames end next."""
        self._waiting = 0
        """Strict: how many of them still have no command."""
        self._left = 0
        """Strict: how many of them are not integrated yet."""
        self._arrived: list[Member] = []
        """Strict, without the barrier: those of them whose commands are in, not integrated yet."""
        self._barrier = self.interactions is not None
        """Strict: the frames of this tick wait for all their commands (interactions; else those whose
        commands are in go at each advance)."""
        self.stopping = False
        self.batch_min = batch_min

    # --- members ---------------------------------------------------------------------------------

    def add(self, core: MemberCore, vehicle_id: str, offset_ned_m=(0.0, 0.0, 0.0)) -> Member:
        """A member from the world's present time on."""
        with self.lock:
            member = Member(core, vehicle_id, tuple(float(x) for x in offset_ned_m), self._spawned,
                            epoch_us=self.now_us - core.t_us, heard_s=self.clock())
            member.timed()
            self._spawned += 1
            self._clock_origin()   # the interactive clock runs from the first member on
            core.world, core.member = self, member
            self.members.append(member)
            self._plan()
        return member

    def remove(self, member: Member) -> None:
        """The member leaves; a thread waiting in its step raises Cancelled."""
        with self.lock:
            if member in self.members:
                self.members.remove(member)
            member.cancelled = True
            member.pending = member.then = None
            self._plan()

    def restart(self, member: Member) -> None:
        """Before the member's reset: its t = 0 is the world's time of its state now; a command
        that was waiting is dropped."""
        with self.lock:
            member.epoch_us = member.world_us
            member.pending = member.then = None
            member.dv_ned = None

    def restarted(self, member: Member) -> None:
        """After the reset (its dt may be another): its next frame."""
        with self.lock:
            member.timed()
            self._plan()

    def stop(self) -> None:
        """Every waiting member thread raises Cancelled."""
        with self.lock:
            self.stopping = True
            for m in self.members:
                m.cancelled = True

    # --- commands --------------------------------------------------------------------------------

    def submit(self, member: Member, volts_v, then) -> None:
        """The member's command for its next frame; then() once that frame is done."""
        with self.lock:
            if member.cancelled:
                return
            if member.frozen:
                self._thaw(member)
            first = member.pending is None
            member.pending, member.then = tuple(volts_v), then
            member.driven, member.heard_s = True, self.clock()
            if first and member.due:
                self._waiting -= 1
                if not self._barrier:
                    self._arrived.append(member)
        if self.wake is not None:
            self.wake()

    def step_blocking(self, member: Member, volts_v) -> None:
        """`submit` from a member's own thread, waiting until the frame is done; Cancelled if the
        member is despawned or the world stops meanwhile."""
        done = threading.Event()
        self.submit(member, volts_v, done.set)
        while not done.wait(BLOCK_POLL_S):
            if member.cancelled or self.stopping:
                raise Cancelled()
        if member.cancelled:
            raise Cancelled()

    # --- time ------------------------------------------------------------------------------------

    def next_due_s(self) -> float | None:
        """Interactive: the wall time at which the next frame ends; strict: None (commands decide)."""
        if self.realtime is None:
            return None
        with self.lock:
            active = [m for m in self.members if not m.frozen]
            if not active:
                return None
            wall0, us0 = self._clock_origin()
            return wall0 + (min(m.end_us for m in active) - us0) / (self.realtime * 1e6)

    def _clock_origin(self) -> tuple[float, int]:
        if self._origin is None:
            self._origin = (self.clock(), self.now_us)
        return self._origin

    def advance(self) -> WorldReport:
        """Integrate every frame that is due (strict: as the module says; interactive: whose end the
        wall clock has reached), each stepped member's `then` called as soon as its frame is done
        (`_integrate`), the tick listeners after each complete tick."""
        report = WorldReport()
        while report.frames < MAX_FRAMES_PER_ADVANCE:
            with self.lock:
                due = self._ready(report)
                if not due:
                    break
                if not self._integrate(due, report):
                    continue
            for listener in self.tick_listeners:
                listener(self)
        return report

    def _ready(self, report: WorldReport) -> list[Member]:
        if self.realtime is None:
            if not self._barrier:
                due, self._arrived = self._arrived, []
                return due
            return self._due if self._due and self._waiting == 0 else []
        now_s = self.clock()
        self._stragglers(now_s, report)
        active = [m for m in self.members if not m.frozen]
        if not active:
            return []
        end_us = min(m.end_us for m in active)
        wall0, us0 = self._clock_origin()
        if wall0 + (end_us - us0) / (self.realtime * 1e6) > now_s:
            return []
        return [m for m in active if m.end_us == end_us]

    def _integrate(self, due: list[Member], report: WorldReport) -> bool:
        """The due frames, in groups (one member, or a batch); each group's members answered (their
        `then`) right after it, so that the first drivers go on while the others step. Contacts and
        downwash come before, from the states before any of these frames: the order changes no bit.
        True if the tick is complete (every frame that ends at its time integrated)."""
        if self.interactions is not None:
            report.contacts += self._interact()
        end_us = due[0].end_us
        batches = {}
        batching = len(due) >= self.batch_min
        for m in due:
            if m.pending is None:   # interactive: its command is late, or it was never driven
                m.pending = m.core.sim.volts_v
                m.missed += m.driven
            if m.dv_ned is not None:
                m.core.sim.add_velocity_ned(tuple(m.dv_ned.tolist()))
                m.dv_ned = None
            key = m.core.batch_key() if batching else None
            group = None if key is None else batches.get(key)
            if group is None:
                batches[id(m) if key is None else key] = [m]
            else:
                group.append(m)
        done = 0
        try:
            for group in batches.values():
                if len(group) > 1:
                    VehicleCore.step_together([m.core for m in group], [m.pending for m in group])
                else:
                    group[0].core.integrate(group[0].pending)
                self.now_us = end_us
                next_us = _next_end_us(group[0].core.sim)   # a batch's members share k and dt
                for m in group:
                    m.end_us = m.epoch_us + next_us
                    done += 1
                    then, m.pending, m.then = m.then, None, None
                    report.frames += 1
                    if then is not None:
                        try:
                            then()
                        except Exception:   # a bug in one member's answer must not stop the world
                            log.exception("member %s: its frame's answer failed", m.vehicle_id)
        finally:
            complete = self._integrated(due, end_us, done)
        return complete

    def _integrated(self, due: list[Member], end_us: int, done: int) -> bool:
        """After `_integrate` of `due` (frames ending at end_us), `done` of them integrated: the next
        tick planned once this one is complete (True); strict without the barrier, the tick goes on
        with the others (False), and a member of `due` left over (an error) goes again."""
        if self._barrier or self.realtime is not None:
            self._plan()
            return True
        self._left -= done
        for m in due:
            if m.end_us != end_us:
                m.due = False
            elif m.pending is not None:
                self._arrived.append(m)
        if self._left:
            return False
        self._plan()
        return True

    def _plan(self) -> None:
        """Strict: the members whose frames end next, and how many of them lack a command."""
        if self.realtime is not None:
            return
        for m in self._due:   # a member removed since is due no more
            m.due = False
        if not self.members:
            self._due, self._waiting, self._left, self._arrived = [], 0, 0, []
            return
        end_us = min(map(_END_US, self.members))
        due, arrived = [], []
        for m in self.members:
            m.due = m.end_us == end_us
            if m.due:
                due.append(m)
                if m.pending is not None:
                    arrived.append(m)
        self._due, self._waiting, self._left = due, len(due) - len(arrived), len(due)
        self._arrived = [] if self._barrier else arrived

    # --- interactive clock: stragglers ------------------------------------------------------------

    def _stragglers(self, now_s: float, report: WorldReport) -> None:
        for m in list(self.members):
            if not m.driven:
                continue
            silent_s = now_s - m.heard_s
            if silent_s >= 2 * self.straggler_s:
                self.members.remove(m)
                m.cancelled = True
                report.removed.append(m)
                log.warning("member %s silent %.1f s: removed", m.vehicle_id, silent_s)
            elif silent_s >= self.straggler_s and not m.frozen:
                m.frozen = True
                report.frozen.append(m)
                log.warning("member %s silent %.1f s: frozen", m.vehicle_id, silent_s)

    def _thaw(self, member: Member) -> None:
        """A frozen member's driver is back: it goes on from the world's time."""
        member.frozen = False
        member.epoch_us += max(0, self._world_time_us() - member.world_us)
        member.timed()

    def _world_time_us(self) -> int:
        wall0, us0 = self._clock_origin()
        return us0 + int((self.clock() - wall0) * self.realtime * 1e6)

    # --- between members -------------------------------------------------------------------------

    def _interact(self) -> list:
        """Contacts and downwash (vehicle.interactions) from every member's latest state;
        (member, member, vehicle.interactions.Contact) of each contact."""
        members = [m for m in self.members if not m.frozen]
        sims = [m.core.sim for m in members]
        pos = np.array([np.add(m.offset_ned_m, frames.enu_to_ned(s.pos_enu_m)) for m, s in zip(members, sims)])
        found = []
        p = self.interactions
        if p.collisions:
            vel = np.array([frames.enu_to_ned(s.vel_enu_mps) for s in sims])
            for i, m in enumerate(members):
                if m.dv_ned is not None:
                    vel[i] += m.dv_ned
            mass = np.array([s.params.airframe.mass_kg for s in sims])
            contacts, dv = physics.collisions(pos, vel, mass, p)
            for c in contacts:
                found.append((members[c.i], members[c.j], c))
            for i in sorted({i for c in contacts for i in (c.i, c.j)}):
                m = members[i]
                m.dv_ned = dv[i] if m.dv_ned is None else m.dv_ned + dv[i]
        if p.downwash:
            thrust = np.array([s.rotor_inputs()[0] for s in sims])
            rho = np.array([s.params.air.density_kgpm3 for s in sims])
            air = physics.downwash_air_ned(pos, thrust, p, rho)
            for i, m in enumerate(members):   # held by each until the next group of frames
                m.core.sim.set_external_air_ned(tuple(air[i].tolist()) if air[i, 2] != 0.0 else None)
        return found

    def summary(self) -> list[tuple[str, int, bool]]:
        """(vehicle id, missed ticks, frozen) of every member, for the fleet's telemetry."""
        return [(m.vehicle_id, m.missed, m.frozen) for m in self.members]

