"""The state's layout: its components by name, each a run of consecutive entries of the state tuple.

A state is a flat tuple of floats (one vehicle) or of (N,) arrays (a batch). Its components, in
order (world frame ENU, body frame FLU):

    pos_enu_m        (3)  position, m
    vel_enu_mps      (3)  velocity, m/s
    attitude         (4)  unit quaternion (w, x, y, z), body FLU to world ENU, for
                          `integration.attitude = "quaternion"`;
                     (3)  the paper's Z-Y-X Euler angles (roll, pitch, yaw), rad, for "euler"
    rates_radps_flu  (3)  body rates (p, q, r), rad/s
    rotor_radps      (n)  rotor speeds, rad/s, one per rotor of the airframe's rotor layout
                          (vehicle/mixer.py), in its wire order
    battery_soc      (1)  the pack's state of charge, 0..1 (only with `battery.enabled`)

A new component is added here (`state_layout` and `initial_state`) and in the model's derivative;
the integrator and the simulation address the state only through a layout.
"""
from __future__ import annotations

import functools
import itertools
from typing import Callable, Iterable

from . import frames
from .params import Params

ATTITUDE_SIZES = {"quaternion": 4, "euler": 3}


class StateLayout:
    """The components of a state tuple in order, with their sizes and slices computed once.

    `slices[name]` reads a component: `state[layout.slices["rotor_radps"]]`; `pack(**components)`
    builds a state from all components by name (a component of the wrong size is a ValueError);
    `replacer(*names)` makes a function that returns a state with some components replaced.
    """

    def __init__(self, components: Iterable[tuple[str, int]], attitude: str):
        self.attitude = attitude
        """The attitude component's form: "quaternion" or "euler"."""
        self.sizes: dict[str, int] = dict(components)
        self.names = tuple(self.sizes)
        starts = itertools.accumulate(self.sizes.values(), initial=0)
        self.slices: dict[str, slice] = {name: slice(start, start + self.sizes[name])
                                         for name, start in zip(self.names, starts)}
        self.size = sum(self.sizes.values())
        self.pack: Callable[..., tuple] = self._generate("pack", self.names, from_state=False)
        self._replacers: dict[tuple[str, ...], Callable[..., tuple]] = {}

    def __repr__(self) -> str:
        parts = ", ".join(f"{name}: {self.sizes[name]}" for name in self.names)
        return f"StateLayout({parts}; attitude {self.attitude})"

    def replacer(self, *names: str) -> Callable[..., tuple]:
        """replace(state, *components) -> state with the components `names` (in this order) replaced."""
        if names not in self._replacers:
            self._replacers[names] = self._generate("replace", names, from_state=True)
        return self._replacers[names]

    def _generate(self, fn: str, names: tuple[str, ...], from_state: bool) -> Callable[..., tuple]:
        """fn([state,] *components named `names`): the entries e0, e1, ... unpacked from `state`, then
        from each component in its place, returned as one tuple. Generated unrolled: the state is
        rebuilt at every stage of every RK4 step, where star-unpacking the components into a tuple
        costs twice as much and concatenating them a third more."""
        unknown = [name for name in names if name not in self.slices]
        if unknown:
            raise KeyError(f"no state component {unknown} in {self}")

        def entries(sl: slice) -> str:
            return "".join(f"e{i}, " for i in range(sl.start, sl.stop))

        everything = entries(slice(0, self.size))
        args = ("state", *names) if from_state else names
        lines = [f"def {fn}({', '.join(args)}):"]
        if from_state:
            lines.append(f"    {everything}= state")
        lines += [f"    {entries(self.slices[name])}= {name}" for name in names]
        lines += [f"    return ({everything})\n"]
        ns: dict = {}
        exec("\n".join(lines), ns)  # generated from the template above only
        return ns[fn]


def state_layout(params: Params) -> StateLayout:
    """The layout of the state for the attitude form and airframe of params (one shared object)."""
    return _layout(params.integration.attitude, params.airframe.rotor_count, params.battery.enabled)


@functools.cache
def _layout(attitude: str, rotor_count: int, battery: bool = False) -> StateLayout:
    extra = (("battery_soc", 1),) if battery else ()
    return StateLayout((("pos_enu_m", 3), ("vel_enu_mps", 3), ("attitude", ATTITUDE_SIZES[attitude]),
                        ("rates_radps_flu", 3), ("rotor_radps", rotor_count), *extra), attitude)


def initial_state(params: Params) -> tuple:
    """The state at t = 0 (floats) from params.initial, whose attitude is given as Euler angles."""
    layout, ini = state_layout(params), params.initial
    att = frames.euler_to_quat(*ini.euler_rad) if layout.attitude == "quaternion" else ini.euler_rad
    extra = {"battery_soc": (params.battery.soc_init,)} if params.battery.enabled else {}
    return layout.pack(pos_enu_m=ini.pos_enu_m, vel_enu_mps=ini.vel_enu_mps, attitude=att,
                       rates_radps_flu=ini.rates_radps_flu, rotor_radps=ini.rotor_radps, **extra)
