"""The seam between the SITL's loop and its telemetry fan-out (Zenoh).

The loop calls a `Telemetry` after every frame and reset, on every event and on parameter changes;
`from_args` builds the one the command line asks for. A fleet (`python -m sitl --fleet`) has one
`FleetTelemetry` (`fleet_from_args`): a Telemetry per member, the world's ticks and events, and the
fleet's spawn/despawn/members queries for its loop to answer, all through one publisher process. Publishing must never block the loop.
Declaring the options imports no zenoh: with --no-zenoh the SITL runs without eclipse-zenoh
(sitl.zenoh_telemetry and zenoh are imported only when Zenoh is on).

`--instance N` (sitl.options) moves the Zenoh defaults: in peer mode, without --zenoh-listen or
--zenoh-config, instance N listens on tcp/127.0.0.1:7447+N; with no Zenoh session option at all,
an instance N > 0 also connects to tcp/127.0.0.1:7447 (instance 0's), so that one subscriber
there sees every instance (Zenoh peers tell each other whom they know), and every instance
connects to a view's VIEW_ENDPOINT (tcp/127.0.0.1:7440), so that a view already running has its
samples from the first frame. Nothing listening there costs nothing but a retry now and then.
"""
from __future__ import annotations

import argparse
import logging
import os
from typing import Protocol

from wire.zenoh import DEFAULT_PREFIX, VIEW_ENDPOINT, local_endpoint

from .options import OptionError
from .zenoh_session import LOCAL_ENDPOINT, PRIORITIES, add_session_arguments, session_config

log = logging.getLogger(__name__)


class Telemetry(Protocol):
    def frame(self, sim) -> None:
        """After each step and after each reset: `sim` (a vehicle.Simulation) holds the state of t_k."""

    def event(self, kind: str, text: str) -> None:
        """kind: 'reset', 'rejected', 'statustext', ...; text: a human-readable line."""

    def params(self, values: dict[str, float]) -> None:
        """All MAVLink parameters (name -> value), at start and after every change."""

    def close(self) -> None:
        ...


class NullTelemetry:
    """No fan-out: every call returns at once."""

    def frame(self, sim) -> None:
        pass

    def event(self, kind: str, text: str) -> None:
        pass

    def params(self, values: dict[str, float]) -> None:
        pass

    def close(self) -> None:
        pass


class FleetTelemetry(Protocol):
    """A fleet's telemetry (docs/zenoh.md section 9): its members', the world's, the fleet's queries."""

    def member(self, vehicle_id: str, offset_ned_m: tuple[float, float, float], home=None) -> Telemetry:
        """A new member's Telemetry, its keys and samples exactly as the vehicle alone; offset_ned_m:
        its home from the world origin (m, NED); home: its sitl.geo.Home (its ROS 2 GNSS fix's
        origin; None: the default home). Its close() means despawned: its keys go. Raises
        ValueError (one line) for an id that cannot be a key chunk or is taken."""

    def world(self, t_us: int, members: list[tuple[str, int, bool]]) -> None:
        """Once a world tick at world time t_us: (vehicle id, missed ticks so far, frozen) of every
        member; the fleet sample every --zenoh-every-th call."""

    def event(self, kind: str, text: str, vehicle_ids: list[str]) -> None:
        """A fleet event: kind 'collision', 'spawn', 'despawn', 'frozen', 'removed' or 'missed'."""

    def fileno(self) -> int | None:
        """A descriptor readable while queries wait for requests(); None when none ever come."""

    def requests(self) -> list[tuple[int, str, dict]]:
        """Queries waiting: (request id, one of wire.fleet.FLEET_QUERIES, its JSON payload, {} if none)."""

    def answer(self, request_id: int, reply: dict) -> None:
        """The reply to a request, a JSON object; {"error": "..."} refuses (Zenoh's error reply)."""

    def close(self) -> None:
        ...


class NullFleetTelemetry:
    """No fan-out (--no-zenoh): members get NullTelemetry, no query ever comes."""

    def member(self, vehicle_id: str, offset_ned_m: tuple[float, float, float], home=None) -> Telemetry:
        return NullTelemetry()

    def world(self, t_us: int, members: list[tuple[str, int, bool]]) -> None:
        pass

    def event(self, kind: str, text: str, vehicle_ids: list[str]) -> None:
        pass

    def fileno(self) -> None:
        return None

    def requests(self) -> list[tuple[int, str, dict]]:
        return []

    def answer(self, request_id: int, reply: dict) -> None:
        pass

    def close(self) -> None:
        pass


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Telemetry options of `python -m sitl` (docs/zenoh.md)."""
    group = parser.add_argument_group("Zenoh telemetry (docs/zenoh.md)")
    group.add_argument("--no-zenoh", action="store_true", help="publish nothing on Zenoh")
    add_session_arguments(group)
    group.add_argument("--zenoh-prefix", default=DEFAULT_PREFIX, metavar="PREFIX",
                       help=f"keys are PREFIX/ID/state, ... (default {DEFAULT_PREFIX})")
    group.add_argument("--vehicle-id", metavar="ID", help="the ID of the keys (default: the MAVLink system id)")
    group.add_argument("--zenoh-every", type=int, default=1, metavar="K",
                       help="publish state, motors and wind every K-th frame (default 1: every frame)")
    group.add_argument("--zenoh-priority", choices=PRIORITIES, default="idle",
                       help="CPU priority of the publisher process: idle (default: only CPU time the "
                            "simulation leaves over; samples are dropped on a saturated machine) or normal")
    group.add_argument("--ros2", action="store_true",
                       help="also publish standard ROS 2 topics, rmw_zenoh and zenoh-bridge-ros2dds style (docs/ros2.md)")
    group.add_argument("--ros2-namespace", metavar="NS",
                       help="the vehicle's ROS 2 namespace (default /PREFIX/vehicleID)")
    group.add_argument("--ros2-domain-id", type=int, metavar="N",
                       help="the ROS 2 domain id (default $ROS_DOMAIN_ID, else 0)")


def from_args(args: argparse.Namespace, vehicle_id: int, instance: int = 0) -> Telemetry:
    """The telemetry the parsed options ask for, its Zenoh session open; raises OptionError with a
    one-line message (bad option, endpoint or config file, port in use, no router in client mode)."""
    if args.no_zenoh:
        if args.ros2:
            raise OptionError("--ros2 publishes on Zenoh: it cannot go with --no-zenoh")
        return NullTelemetry()
    from .zenoh_telemetry import ZenohTelemetry

    vid = args.vehicle_id if args.vehicle_id is not None else str(vehicle_id)
    session = instance_session(args, instance)
    try:
        session_config(session, serves=True)  # the options' mistakes found here, before a process starts
        telemetry = ZenohTelemetry(session_argv(session), args.zenoh_prefix, vid, args.zenoh_every,
                                   args.zenoh_priority, ros2_argv(args, vid))
    except ValueError as e:
        raise OptionError(str(e)) from None
    log.info("Zenoh telemetry on %s/%s/*: %s", args.zenoh_prefix, vid, telemetry.description)
    return telemetry


def fleet_from_args(args: argparse.Namespace, instance: int) -> FleetTelemetry:
    """The fleet telemetry the parsed options ask for: one publisher process for every member, its
    session as instance `instance` (the fleet's first) would open it alone; NullFleetTelemetry with
    --no-zenoh. With --ros2, every member's ROS 2 topics in its namespace /PREFIX/vehicle<id> and
    the world's /clock (docs/ros2.md). Raises OptionError with a one-line message (as from_args,
    and for --vehicle-id or --ros2-namespace, which name one vehicle's keys or topics)."""
    if args.no_zenoh:
        if args.ros2:
            raise OptionError("--ros2 publishes on Zenoh: it cannot go with --no-zenoh")
        return NullFleetTelemetry()
    if args.vehicle_id is not None:
        raise OptionError("--vehicle-id names one vehicle's keys: a fleet's members have their own ids")
    if args.ros2_namespace is not None:
        raise OptionError("--ros2-namespace names one vehicle's topics: a fleet's members have "
                          "/PREFIX/vehicle<id> each")
    from .zenoh_telemetry import ZenohFleetTelemetry

    session = instance_session(args, instance)
    try:
        session_config(session, serves=True)  # the options' mistakes found here, before a process starts
        telemetry = ZenohFleetTelemetry(session_argv(session), args.zenoh_prefix, instance, args.zenoh_every,
                                        args.zenoh_priority, ros2_domain_id=fleet_ros2_domain(args, instance))
    except ValueError as e:
        raise OptionError(str(e)) from None
    log.info("Zenoh fleet telemetry on %s/*: %s", args.zenoh_prefix, telemetry.description)
    return telemetry


def instance_session(args: argparse.Namespace, instance: int) -> argparse.Namespace:
    """The session options of instance N (module docstring), with the endpoints it defaults to
    written out."""
    defaults = not (args.zenoh_listen or args.zenoh_connect or args.zenoh_config or args.zenoh_mode)
    peer_default_listen = not (args.zenoh_listen or args.zenoh_config) and args.zenoh_mode != "client"
    return argparse.Namespace(**{
        **vars(args),
        "zenoh_listen": [local_endpoint(instance)] if peer_default_listen else args.zenoh_listen,
        "zenoh_connect": ([LOCAL_ENDPOINT] if instance else []) + [VIEW_ENDPOINT] if defaults else args.zenoh_connect})


def session_argv(args: argparse.Namespace) -> list[str]:
    """The options of add_session_arguments, back as command-line arguments (for the publisher)."""
    argv = ["--zenoh-mode", args.zenoh_mode] if args.zenoh_mode else []
    argv += [f"--zenoh-listen={e}" for e in args.zenoh_listen]
    argv += [f"--zenoh-connect={e}" for e in args.zenoh_connect]
    if args.zenoh_config:
        argv.append(f"--zenoh-config={os.path.abspath(args.zenoh_config)}")
    return argv


def ros2_namespace(args: argparse.Namespace, vehicle_id: str) -> str:
    """--ros2-namespace, or /PREFIX/vehicleID ('/' chunks of the prefix kept, other characters
    ROS 2 names refuse replaced by '_'); raises ValueError if it is no valid ROS 2 name."""
    from wire.ros2_graph import check_name, default_namespace

    if args.ros2_namespace is not None:
        return check_name(args.ros2_namespace, "--ros2-namespace")
    return default_namespace(args.zenoh_prefix, f"vehicle{vehicle_id}",
                             "the ROS 2 namespace from --zenoh-prefix (give --ros2-namespace)")


def fleet_ros2_domain(args: argparse.Namespace, instance: int) -> int | None:
    """The ROS 2 domain of a fleet's members with --ros2 (None without); raises ValueError if the
    prefix makes no valid namespace."""
    if not args.ros2:
        return None
    from wire.fleet import fleet_id
    from wire.ros2_graph import default_namespace, domain_id

    default_namespace(args.zenoh_prefix, fleet_id(instance))   # checks the PREFIX of every /PREFIX/vehicle<id>
    return domain_id(args.ros2_domain_id, os.environ)


def ros2_argv(args: argparse.Namespace, vehicle_id: str) -> list[str]:
    """The publisher's ROS 2 options: none without --ros2."""
    if not args.ros2:
        return []
    from wire.ros2_graph import domain_id

    domain = domain_id(args.ros2_domain_id, os.environ)
    return ["--ros2-namespace", ros2_namespace(args, vehicle_id), "--ros2-domain-id", str(domain),
            "--home", args.home]
