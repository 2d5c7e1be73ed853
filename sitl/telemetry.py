"""The seam between the SITL's loop and its telemetry fan-out (Zenoh, issue 4).

The loop calls a `Telemetry` after every frame and reset, on every event and on parameter changes;
`from_args` builds the one the command line asks for. Publishing must never block the loop.
"""
from __future__ import annotations

import argparse
from typing import Protocol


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
    """Telemetry options of `python -m sitl` (none yet: the Zenoh issue adds them)."""


def from_args(args: argparse.Namespace, vehicle_id: int) -> Telemetry:
    """The telemetry the parsed options ask for; raises ValueError with a one-line message."""
    return NullTelemetry()
