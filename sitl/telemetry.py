"""The seam between the SITL's loop and its telemetry fan-out (Zenoh).

The loop calls a `Telemetry` after every frame and reset, on every event and on parameter changes;
`from_args` builds the one the command line asks for. Publishing must never block the loop.
"""
from __future__ import annotations

import argparse
import logging
import os
from typing import Protocol

from .zenoh_session import add_session_arguments, session_config
from .zenoh_publisher import DEFAULT_PREFIX, PRIORITIES
from .zenoh_telemetry import ZenohTelemetry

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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Telemetry options of `python -m sitl` (README.md)."""
    group = parser.add_argument_group("Zenoh telemetry (README.md)")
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


def from_args(args: argparse.Namespace, vehicle_id: int) -> Telemetry:
    """The telemetry the parsed options ask for, its Zenoh session open; raises ValueError with a
    one-line message (bad option, endpoint or config file, port in use, no router in client mode)."""
    if args.no_zenoh:
        return NullTelemetry()
    vid = args.vehicle_id if args.vehicle_id is not None else str(vehicle_id)
    session_config(args, serves=True)  # the options' mistakes found here, before a process starts
    telemetry = ZenohTelemetry(session_argv(args), args.zenoh_prefix, vid, args.zenoh_every, args.zenoh_priority)
    log.info("Zenoh telemetry on %s/%s/*: %s", args.zenoh_prefix, vid, telemetry.description)
    return telemetry


def session_argv(args: argparse.Namespace) -> list[str]:
    """The options of add_session_arguments, back as command-line arguments (for the publisher)."""
    argv = ["--zenoh-mode", args.zenoh_mode] if args.zenoh_mode else []
    argv += [f"--zenoh-listen={e}" for e in args.zenoh_listen]
    argv += [f"--zenoh-connect={e}" for e in args.zenoh_connect]
    if args.zenoh_config:
        argv.append(f"--zenoh-config={os.path.abspath(args.zenoh_config)}")
    return argv
