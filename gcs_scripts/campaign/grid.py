"""The flights of a campaign: cells (one combination of axis values each) times seeds per cell.

Flight f is replicate r = f mod per_cell of cell c = f div per_cell; cells are numbered in the
order of the axes' Cartesian product, the last axis varying fastest. Each flight's wind seed is
drawn from numpy's SeedSequence of the spec's entropy and the flight's (cell, replicate), or its
replicate alone with common seeds (every cell then meets the same winds): it depends on what the
flight is, never on the chunk that flies it, the worker or the order chunks finish in.
"""
from __future__ import annotations

import itertools

import numpy as np

from vehicle import ParamError, Params

from . import families
from .spec import Spec, SpecError

SEED_BITS = 24
"""Wind seeds lie in [0, 2^24): what WIND_SEED carries over MAVLink, so a SITL can fly any flight again."""


def cell_values(spec: Spec, cell: int) -> tuple[float, ...]:
    """The axis values of cell `cell`, one per axis in the spec's order."""
    out = []
    for axis in reversed(spec.axes):
        cell, i = divmod(cell, len(axis.values))
        out.append(axis.values[i])
    return tuple(reversed(out))


def cell_params(spec: Spec, base: Params, cell: int) -> Params:
    """`base` (the flight's params before the axes) with cell `cell`'s axis values set."""
    p = base
    for axis, value in zip(spec.axes, cell_values(spec, cell)):
        p = families.set_value(p, axis.name, value)
    return p


def check_cells(spec: Spec, base: Params) -> None:
    """SpecError naming the first cell whose combination of values the vehicle refuses."""
    ranges = [range(len(a.values)) for a in spec.axes]
    for cell, index in enumerate(itertools.product(*ranges)):
        try:
            p = base
            for axis, i in zip(spec.axes, index):
                p = families.set_value(p, axis.name, axis.values[i])
        except ParamError as e:
            values = ", ".join(f"{a.name}={a.values[i]:g}" for a, i in zip(spec.axes, index))
            raise SpecError(f"{spec.source}: cell {cell} ({values}): {e}") from None


def flight_seeds(spec: Spec, flights: np.ndarray) -> np.ndarray:
    """The wind seed of each flight index, int64 in [0, 2^24)."""
    out = np.empty(len(flights), dtype=np.int64)
    for j, f in enumerate(flights):
        cell, rep = divmod(int(f), spec.per_cell)
        key = (rep,) if spec.common_seeds else (cell, rep)
        state = np.random.SeedSequence(spec.entropy, spawn_key=key).generate_state(1, np.uint32)[0]
        out[j] = int(state) >> (32 - SEED_BITS)
    return out
