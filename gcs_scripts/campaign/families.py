"""The parameter families a campaign can sweep, each a set of names with limits and a way to set a
value on the vehicle's Params.

Today there is one family, the SITL's MAVLink parameters (wire.params: SIM_*, WIND_*, INIT_*, and
the GND_, AIR_, AGUST_, DRAG_, BAT_ ones beside them), with the ranges the SITL itself enforces. A
future family (the fault parameters of issue 21, say FAULT_*) plugs in as one more `Family` in
FAMILIES: the spec, the grid, the table and the report only ever ask a family whether it knows a
name, what its limits are and to set a value.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from vehicle import ParamError, Params
from wire import params as wire_params


@dataclass(frozen=True)
class Family:
    """A set of named parameters: `knows(name)`, `limits(name)` -> (lo, hi, unit), and
    `apply(params, name, value)` -> a validated copy of params (ParamError naming the refusal)."""

    label: str
    knows: Callable[[str], bool]
    limits: Callable[[str], tuple[float, float, str]]
    apply: Callable[[Params, str, float], Params]


def _wire_limits(name: str) -> tuple[float, float, str]:
    spec = wire_params.BY_NAME[name]
    return float(spec.lo), float(spec.hi), spec.unit


MAVLINK = Family("the SITL's parameters (docs/sitl.md)", wire_params.BY_NAME.__contains__, _wire_limits,
                 wire_params.with_value)

FAMILIES: tuple[Family, ...] = (MAVLINK,)
"""Every family a spec may name parameters of, asked in order."""

NOT_SWEPT = {
    "WIND_SEED": "the wind seeds are the campaign's own ([seeds]), one per flight",
    "SIM_DT": "the frame period is the plan's: set it in [params]",
    "SIM_H": "the integration step is the plan's: set it in [params]",
}
"""Parameters a family knows that an axis may not sweep, and why."""


def family_of(name: str) -> Family:
    """The family that knows `name`; ParamError if none does."""
    for family in FAMILIES:
        if family.knows(name):
            return family
    raise ParamError(f"unknown parameter {name} (known: {'; '.join(f.label for f in FAMILIES)})")


def set_value(params: Params, name: str, value: float) -> Params:
    """params with parameter `name` set to value, through its family; ParamError if refused."""
    return family_of(name).apply(params, name, value)
