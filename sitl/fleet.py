"""`python -m sitl --fleet FILE|N`: many vehicles in one process and one world (docs/fleet.md).

Every member is served as alone, by its own profile (sitl.fleet_file builds its options): udp
members by their lock-step link (sitl.server.UdpLink) and ArduPilot members by their JSON
backend's link (the profile's `open_link`) in this process's one loop, their frames answered once
the world has integrated them; PX4 members by their profile's own `run` in a thread of their own,
whose frames block until then (sitl.world). The loop waits on the sockets of the members it serves
(sitl.datagrams.Readers: one epoll, so that a thousand members cost what their datagrams cost), on a wake-up
socket for the autopilot threads and on the telemetry's spawn/despawn queries; after each burst
it lets the world advance, reports contacts, stragglers and missed ticks, and runs the members'
wall-clock duties (heartbeats, streams).

Spawn and despawn at run time: `Fleet.spawn(MemberSpec)` / `Fleet.despawn(vehicle id)`, from the
fleet file at start and from the Zenoh queries (wire.fleet.FLEET_QUERIES). A despawned member's
ground stations get a STATUSTEXT, its autopilot's connection is closed, its endpoints and keys go.
"""
from __future__ import annotations

import dataclasses
import logging
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from wire.fleet import DEFAULT_SPACING_M, fleet_id

from . import datagrams, fleet_file
from . import faults as faults_mod
from .fleet_file import (MAX_MEMBER_INSTANCE, FleetError, MemberSpec, WorldSpec, check_unique, member_from_table,
                         member_namespace)
from .options import OptionError, Options, from_namespace, speed_factor
from .profiles.common.sockets import bind
from .server import UdpLink
from .world import MemberCore, World

log = logging.getLogger("sitl.fleet")

DUTY_PERIOD_S = 0.01
"""The members' wall-clock duties (heartbeats, streams) are looked at this often."""
REPORT_PERIOD_S = 1.0
"""Missed ticks are reported (STATUSTEXT, Zenoh) at most this often per member."""
JOIN_TIMEOUT_S = 3.0
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class WakeUp:
    """How other threads wake the loop: a byte on a socket pair, sent once until the loop drains."""

    def __init__(self):
        self.reader, self.writer = socket.socketpair()
        self.reader.setblocking(False)
        self.writer.setblocking(False)
        self.pending = False
        self.loop_thread: int | None = None
        """The ident of the thread that serves the loop, once it does: its own commands need no
        wake-up (the loop looks at the world after every turn), which saves three system calls."""

    def wake(self) -> None:
        """From any thread but the loop's: the loop's select returns."""
        if not self.pending and threading.get_ident() != self.loop_thread:
            self.pending = True
            try:
                self.writer.send(b"\0")
            except OSError:
                pass

    def drain(self) -> None:
        """The bytes read, then the flag cleared (in this order: a wake between the two sends
        nothing, and the loop looks at the world after this anyway; the other order could read a
        wake's byte and leave the flag set, and no thread could wake the loop again)."""
        try:
            while self.reader.recv(4096):
                pass
        except OSError:
            pass
        self.pending = False

    def close(self) -> None:
        self.reader.close()
        self.writer.close()


class LineAtomic:
    """stdout for the fleet's threads: each thread's text goes out a whole line at a time, so that
    members' endpoint lines printed at once by their threads never interleave."""

    def __init__(self, stream):
        self.stream = stream
        self._lock = threading.Lock()
        self._pending = threading.local()

    def write(self, text: str) -> int:
        pending = getattr(self._pending, "text", "") + text
        head, sep, tail = pending.rpartition("\n")
        self._pending.text = tail
        if sep:
            with self._lock:
                self.stream.write(head + sep)
        return len(text)

    def flush(self) -> None:
        with self._lock:
            self.stream.flush()

    def __getattr__(self, name):
        return getattr(self.stream, name)


@dataclass(eq=False)
class Running:
    """A member being served: its options, core, and its link (udp) or thread (autopilots)."""
    spec: MemberSpec
    opts: Options
    core: MemberCore
    link: object = None
    """Its link when this loop serves it: a sitl.server.UdpLink, or an autopilot profile's
    (`open_link`)."""
    thread: threading.Thread | None = None
    sockets: list = field(default_factory=list)

    @property
    def vehicle_id(self) -> str:
        return self.core.member.vehicle_id


class Fleet:
    def __init__(self, args, world_spec: WorldSpec, telemetry, profile_options: dict, interactions=None,
                 clock=time.monotonic):
        self.args = args
        self.world_spec = world_spec
        self.telemetry = telemetry
        self.profile_options = profile_options
        self.clock = clock
        self.world = World(interactions, world_spec.realtime, world_spec.straggler_s, clock)
        self.running: dict[str, Running] = {}
        self.spawned = 0
        self.readers = datagrams.Readers()
        self.waker = WakeUp()
        self.readers.register(self.waker.reader, self.waker.drain)
        self.world.wake = self.waker.wake
        fd = telemetry.fileno()
        if fd is not None:   # a fan-out (not --no-zenoh): its queries, and the world's ticks for it
            self.readers.register(fd, self._serve_requests)
            self.world.tick_listeners.append(lambda w: telemetry.world(w.now_us, w.summary()))
        self.schedule: list[tuple[int, int, str, MemberSpec]] = []
        """(world time us, order, 'spawn' or 'despawn', member) of the fleet file's later spawns and
        despawns, earliest first; acted on after the frames that reach their time."""
        self._spin_s = 0.0
        self._spin_until_s = -1.0
        self._next_duty_s = 0.0
        self._next_report_s = 0.0
        self._reported: dict[str, int] = {}

    # --- members ---------------------------------------------------------------------------------

    def spawn(self, spec: MemberSpec) -> Running:
        """Serve one more member; OptionError/FleetError (one line) if its options or endpoints
        cannot be had (nothing of it is left then)."""
        check_unique([r.spec for r in self.running.values()] + [spec])
        ns = member_namespace(self.args, self.world_spec, spec, self.spawned, self.profile_options)
        opts = from_namespace(ns, MAX_MEMBER_INSTANCE)
        try:
            specs = faults_mod.specs_from_args(ns, opts.params, opts.profile)
            offset = (*spec.offset_ne_m, 0.0)
            telemetry = self.telemetry.member(spec.default_id, offset, opts.home)
            core = MemberCore(opts.params, opts.home, opts.sysid, telemetry)
            core.faults.configure(specs, opts.profile)
            running = Running(spec, opts, core)
            if opts.profile.NAME == "udp":
                self._serve_udp(running)
            else:
                self._check_ports(running)
        except BaseException:
            if opts.tlog:
                opts.tlog.close()
            raise
        self.world.add(core, spec.default_id, offset)
        if running.link is None:
            try:
                self._start_autopilot(running)
            except BaseException:
                self.world.remove(core.member)
                if opts.tlog:
                    opts.tlog.close()
                raise
        self.running[spec.default_id] = running
        self.spawned += 1
        self.telemetry.event("spawn", f"member {spec.default_id} ({opts.profile.NAME}, instance {spec.instance})",
                             [spec.default_id])
        return running

    def _serve_udp(self, running: Running) -> None:
        opts = running.opts
        sock = bind(opts.host, opts.port, socket.SOCK_DGRAM, "--listen")
        opts.port = sock.getsockname()[1]
        print(f"quadsitl: member {running.spec.default_id} listening on udp:{opts.host}:{opts.port} sysid {opts.sysid}",
              flush=True)
        link = UdpLink(running.core, sock, opts.signing_key, opts.tlog, None, spin_s=opts.spin_s,
                       announce_to=opts.gcs_stream, driver_lapse_s=opts.driver_lapse_s)
        link.late_ok = self.world.realtime is not None
        running.link, running.sockets = link, [sock]
        self._spin_s = max(self._spin_s, opts.spin_s)
        self.readers.register(sock, link.read_one)

    def _check_ports(self, running: Running) -> None:
        """An autopilot member's ports are free (its thread binds them: a port in use is told
        here, before it starts)."""
        opts, plan = running.opts, running.opts.plan
        kind = socket.SOCK_STREAM if opts.profile.NAME == "px4" else socket.SOCK_DGRAM
        for host, port, sock_kind, option in ((plan.host, plan.port, kind, opts.profile.SELECTOR),
                                              (opts.host, opts.port, socket.SOCK_DGRAM, "--listen")):
            bind(host, port, sock_kind, option).close()

    def _start_autopilot(self, running: Running) -> None:
        """An autopilot member's link: in this loop where its profile opens one (`open_link`:
        ArduPilot's, whose frames then cost no thread handoff), else its profile's `run` in a
        thread of its own."""
        open_link = getattr(running.opts.profile, "open_link", None)
        if open_link is None:
            self._start_thread(running)
            return
        link = open_link(running.core, running.opts.plan)
        running.link = link
        for sock, handler in link.readers():
            running.sockets.append(sock)
            self.readers.register(sock, handler)
        self._spin_s = max(self._spin_s, running.opts.spin_s)

    def _start_thread(self, running: Running) -> None:
        thread = threading.Thread(target=self._serve_thread, args=(running,), daemon=True,
                                  name=f"member-{running.spec.default_id}")
        running.thread = thread
        thread.start()

    def _serve_thread(self, running: Running) -> None:
        signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)   # signals are the main thread's
        try:
            running.opts.profile.run(running.core, running.opts.plan)
        except datagrams.Cancelled:
            pass
        except OptionError as e:
            log.error("member %s: %s", running.spec.default_id, e)
        except Exception:
            log.exception("member %s failed", running.spec.default_id)
        finally:
            datagrams.forget(threading.get_ident())
            self.world.remove(running.core.member)
            self.waker.wake()

    def despawn(self, vehicle_id: str, why: str = "despawned") -> None:
        """The member leaves the world: its ground stations are told, its thread ends (closing its
        autopilot's connection), its sockets, tlog and keys go. KeyError if there is none."""
        running = self.running.pop(vehicle_id)
        core = running.core
        notice = core.statustext(f"{why}: leaves the world", mavlink2.MAV_SEVERITY_CRITICAL, kind="despawn")
        for listener in core.alert_listeners:
            listener(notice)
        self.world.remove(core.member)
        if running.thread is not None:
            datagrams.cancel(running.thread.ident)
            running.thread.join(JOIN_TIMEOUT_S)
        for sock in running.sockets:
            self.readers.unregister(sock)
            sock.close()
        if running.opts.tlog:
            running.opts.tlog.close()
        core.telemetry.close()
        self.telemetry.event("despawn", f"member {vehicle_id}: {why}", [vehicle_id])
        log.info("member %s %s", vehicle_id, why)

    def plan(self, specs: list[MemberSpec]) -> None:
        """The fleet file's members: those of spawn_s 0 spawned now, the rest and every despawn_s
        on the schedule."""
        for order, spec in enumerate(specs):
            if spec.spawn_s == 0:
                self.spawn(spec)
            else:
                self.schedule.append((round(spec.spawn_s * 1e6), order, "spawn", spec))
            if spec.despawn_s is not None:
                self.schedule.append((round(spec.despawn_s * 1e6), order, "despawn", spec))
        self.schedule.sort(key=lambda e: e[:2])
        if self.schedule:
            self.world.tick_listeners.append(self._scheduled)

    def _scheduled(self, world: World) -> None:
        while self.schedule and self.schedule[0][0] <= world.now_us:
            _, _, what, spec = self.schedule.pop(0)
            try:
                if what == "spawn":
                    self.spawn(spec)
                elif spec.default_id in self.running:
                    self.despawn(spec.default_id, f"despawned at {spec.despawn_s:g} s")
            except (FleetError, OptionError) as e:
                log.error("member %s not spawned at %g s: %s", spec.default_id, spec.spawn_s, e)

    # --- loop ------------------------------------------------------------------------------------

    def serve_forever(self) -> None:
        datagrams.settle_collector()
        self.waker.loop_thread = threading.get_ident()
        while True:
            self.turn()

    def turn(self) -> None:
        now = self.clock()
        timeout = 0.0 if now < self._spin_until_s else self._timeout(now)
        ready = self.readers.ready(timeout)
        for handler in ready:
            handler()
        if ready:
            self._spin_until_s = self.clock() + self._spin_s
        self._after(self.world.advance())
        now = self.clock()
        if now >= self._next_duty_s:
            for running in list(self.running.values()):   # a look at each (1000 members: ~90 us)
                link = running.link
                if link is not None and now >= link.duty_due_s:
                    link.duties_if_due(now)
            self._next_duty_s = now + DUTY_PERIOD_S
        if now >= self._next_report_s:
            self._report_missed()
            self._next_report_s = now + REPORT_PERIOD_S

    def _timeout(self, now: float) -> float:
        limit = min(datagrams.MAX_WAIT_S, max(0.0, self._next_duty_s - now))
        due = self.world.next_due_s()
        return limit if due is None else min(limit, max(0.0, due - now))

    # --- what the world did ------------------------------------------------------------------------

    def _after(self, report) -> None:
        for a, b, contact in report.contacts:
            text = f"collision {a.vehicle_id}-{b.vehicle_id} at {contact.relative_speed_mps:.2f} m/s"
            for m, other in ((a, b), (b, a)):
                notice = m.core.statustext(f"collision with {other.vehicle_id} at {contact.relative_speed_mps:.2f} m/s",
                                           mavlink2.MAV_SEVERITY_WARNING, kind="collision")
                for listener in m.core.alert_listeners:
                    listener(notice)
            self.telemetry.event("collision", text, [a.vehicle_id, b.vehicle_id])
        for m in report.frozen:
            self._notice(m, f"frozen: no command for {self.world.straggler_s:g} s", "frozen")
        for m in report.removed:
            if m.vehicle_id in self.running:
                self.despawn(m.vehicle_id, f"removed: no command for {2 * self.world.straggler_s:g} s")

    def _notice(self, member, text: str, kind: str) -> None:
        notice = member.core.statustext(text, mavlink2.MAV_SEVERITY_WARNING, kind=kind)
        for listener in member.core.alert_listeners:
            listener(notice)
        self.telemetry.event(kind, f"member {member.vehicle_id}: {text}", [member.vehicle_id])

    def _report_missed(self) -> None:
        for running in self.running.values():
            m = running.core.member
            new = m.missed - self._reported.get(m.vehicle_id, 0)
            if new > 0:
                self._reported[m.vehicle_id] = m.missed
                self._notice(m, f"missed {new} ticks ({m.missed} in all)", "missed")

    # --- spawn and despawn over Zenoh ---------------------------------------------------------------

    def _serve_requests(self) -> None:
        for request_id, name, body in self.telemetry.requests():
            self.telemetry.answer(request_id, self.request(name, body))

    def request(self, name: str, body: dict) -> dict:
        """A spawn, despawn or members query (wire.fleet.FLEET_QUERIES) -> its JSON reply."""
        try:
            if name == "spawn":
                instance = max((r.spec.instance for r in self.running.values()), default=-1) + 1
                spec = member_from_table(body, instance, Path.cwd(), "spawn")
                running = self.spawn(spec)
                return {"ok": True, "vehicle_id": running.vehicle_id, "instance": spec.instance,
                        "sysid": running.opts.sysid, "udp_port": running.opts.port}
            if name == "despawn":
                vid = str(body.get("vehicle_id", ""))
                if vid not in self.running:
                    return {"ok": False, "error": f"no member {vid!r}"}
                self.despawn(vid)
                return {"ok": True, "vehicle_id": vid}
            if name == "members":
                return {"ok": True, "members": [self.describe(r) for r in self.running.values()]}
            return {"ok": False, "error": f"unknown query {name!r}"}
        except (FleetError, OptionError, ValueError) as e:
            return {"ok": False, "error": str(e)}

    def describe(self, running: Running) -> dict:
        m = running.core.member
        return {"vehicle_id": m.vehicle_id, "profile": running.opts.profile.NAME, "instance": running.spec.instance,
                "sysid": running.opts.sysid, "udp_port": running.opts.port, "offset_ned_m": list(m.offset_ned_m),
                "t_us": running.core.t_us, "missed": m.missed, "frozen": m.frozen}

    # --- the end -----------------------------------------------------------------------------------

    def close(self) -> None:
        """Every member despawned (threads ended, sockets and tlogs closed)."""
        self.world.stop()
        for running in self.running.values():
            if running.thread is not None:
                datagrams.cancel(running.thread.ident)
        for vid in list(self.running):
            running = self.running[vid]
            if running.thread is not None:
                running.thread.join(JOIN_TIMEOUT_S)
            for sock in running.sockets:
                sock.close()
            if running.opts.tlog:
                running.opts.tlog.close()
            running.core.telemetry.close()
            if running.link is not None:
                log.info("member %s: %s", vid, ", ".join(f"{k} {v}" for k, v in sorted(running.link.stats.items())))
        self.running.clear()
        self.readers.close()
        self.waker.close()


def run(args, profile_options: dict, telemetry_from_args) -> int:
    """`python -m sitl --fleet ...` from its parsed options: every member spawned, then served
    until sitl.server.Stop; OptionError/FleetError (one line) if the fleet cannot start (nothing
    is left running then). telemetry_from_args: sitl.telemetry.fleet_from_args."""
    world_spec, specs = _specs(args)
    interactions = _interactions(args, world_spec)
    if not isinstance(sys.stdout, LineAtomic):
        sys.stdout = LineAtomic(sys.stdout)
    telemetry = telemetry_from_args(args, specs[0].instance)
    fleet = None
    try:
        fleet = Fleet(args, world_spec, telemetry, profile_options, interactions)
        fleet.plan(specs)
        clock = "strict" if world_spec.realtime is None else f"interactive at {world_spec.realtime:g}x"
        print(f"quadsitl: fleet {fleet_id(specs[0].instance)} of {len(fleet.running)} members, {clock} world", flush=True)
        fleet.serve_forever()
    finally:
        if fleet is not None:
            fleet.close()
        telemetry.close()
    return 0


def _specs(args) -> tuple[WorldSpec, list[MemberSpec]]:
    for option, value in (("--listen", args.listen), ("--sysid", args.sysid), ("--vehicle-id", args.vehicle_id),
                          ("--dump-params", args.dump_params)):
        if value is not None:
            raise OptionError(f"{option} is not an option of a fleet: each member's comes from its instance "
                              f"or its table in the fleet file (docs/fleet.md)")
    if not args.instance.isdigit() or int(args.instance) > MAX_MEMBER_INSTANCE:
        raise OptionError(f"--instance {args.instance!r}: must be an integer in [0, {MAX_MEMBER_INSTANCE}]")
    spacing = DEFAULT_SPACING_M if args.spacing is None else _positive(args.spacing, "--spacing")
    world, specs = fleet_file.load(args.fleet, int(args.instance), spacing)
    if args.realtime is not None:
        world = dataclasses.replace(world, realtime=speed_factor(args.realtime, "--realtime"))
    if args.straggler_s is not None:
        if world.realtime is None:
            raise OptionError("--straggler-s acts in an interactive world: give --realtime X too")
        world = dataclasses.replace(world, straggler_s=_positive(args.straggler_s, "--straggler-s"))
    return world, specs


def _positive(text: str, option: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise OptionError(f"{option} {text!r}: not a number") from None
    if not 0 < value < 1e6:
        raise OptionError(f"{option} {text!r}: must be positive")
    return value


def _interactions(args, world: WorldSpec):
    """vehicle.interactions.InteractionParams of the [world.interactions] table and the flags, or
    None when neither asks for any."""
    table = dict(world.interactions)
    if args.collisions:
        table["collisions"] = True
    if args.downwash:
        table["downwash"] = True
    if not table:
        return None
    from vehicle import ParamError
    from vehicle.interactions import InteractionParams

    try:
        return InteractionParams.from_dict(table, source="[world.interactions]")
    except ParamError as e:
        raise OptionError(str(e)) from None
