"""Where each member of a swarm flies: the paper's circle or line, placed once per member.

Member i of N flies the scenario's reference (gcs_scripts.openloop.scenarios.REFERENCES) rotated
about the world's vertical axis by yaw_i and shifted by shift_i (world ENU, m):

- circle: yaw_i = 2 pi i / N about the circle's centre, no shift: the members share one circle,
  phase-shifted by 2 pi i / N (counter-clockwise, all with the reference yaw 0);
- line: no rotation, shifted i * spacing to the north: the members fly abreast, side by side
  across their direction of travel (east), member 0 on the paper's line.

A member's home is the world origin moved by its offset (wire.fleet: north, east, m), here the
horizontal start of its reference, so that it starts where it spawns and its local frame (ENU, the
SITL's position) is the world's shifted by the offset: world = local + offset.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control.interface import FlatOutput
from ..openloop.scenarios import REFERENCES
from ..references import ORDERS

SCENARIOS = ("circle", "line")


@dataclass(frozen=True)
class Formation:
    """N placements of one reference: yaw_rad (N,), shift_enu_m (N, 3), world ENU."""

    name: str
    reference: object
    yaw_rad: np.ndarray
    shift_enu_m: np.ndarray

    @property
    def n(self) -> int:
        return len(self.yaw_rad)

    def world(self, derivatives: np.ndarray) -> np.ndarray:
        """(5, K, 3, N) each member's reference in the world from the base's (5, K, 3) derivatives."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        x, y, z = (derivatives[..., j, None] for j in range(3))
        out = np.stack([c * x - s * y, s * x + c * y, np.broadcast_to(z, x.shape[:-1] + (self.n,))], axis=-2)
        out[0] += self.shift_enu_m.T
        return out

    @property
    def offsets_ne_m(self) -> np.ndarray:
        """(N, 2) each member's home offset (north, east), m: the horizontal start of its reference."""
        start = self.world(self.reference.derivatives([0.0]))[0, 0]    # (3, N) ENU
        return np.stack([start[1], start[0]], axis=1)

    def local(self, derivatives: np.ndarray) -> np.ndarray:
        """(5, K, 3, N) each member's reference in its own local frame (world minus its offset)."""
        out = self.world(derivatives)
        north, east = self.offsets_ne_m.T
        out[0, :, 0] -= east
        out[0, :, 1] -= north
        return out

    def flat_outputs(self, t_s, groups=(slice(None),)) -> list[list[FlatOutput]]:
        """Per time of t_s, per slice of members in `groups`, their references (local frames) as
        one FlatOutput of (members,) arrays, yaw 0."""
        d = self.local(self.reference.derivatives(t_s))
        return [[FlatOutput(*(tuple(d[k, i][:, s]) for k in range(ORDERS))) for s in groups]
                for i in range(d.shape[1])]


def formation(name: str, n: int, spacing_m: float, radius_m: float | None = None) -> Formation:
    """The swarm of `n` members on scenario `name` (circle: radius_m, default the paper's; line:
    abreast, spacing_m apart)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown swarm scenario {name!r} (known: {', '.join(SCENARIOS)})")
    if n < 1:
        raise ValueError(f"a swarm has at least one member, not {n}")
    reference = REFERENCES[name]
    if name == "circle":
        if radius_m is not None:
            reference = type(reference)(radius_m=radius_m, altitude_m=reference.altitude_m,
                                        period_s=reference.period_s, duration_s=reference.duration_s,
                                        centre_en_m=reference.centre_en_m)
        return Formation(name, reference, 2.0 * math.pi * np.arange(n) / n, np.zeros((n, 3)))
    shift = np.zeros((n, 3))
    shift[:, 1] = spacing_m * np.arange(n)
    return Formation(name, reference, np.zeros(n), shift)
