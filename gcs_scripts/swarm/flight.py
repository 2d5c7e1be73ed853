"""A swarm's flight closed loop: every member set up on its start point, reset, then flown frame
by frame in lock step with the vectorised reference controller (gcs_scripts.control: its
arithmetic runs on (N,) arrays, a member's bits the same as alone), one instance per group of
members (gcs_scripts.swarm.groups: the client controls one group while the SITL integrates the
others).

Setup, through gcs_scripts.swarm.link: the vehicle every member holds is read back (all model
and wind parameters; they must be the same vehicle, the controller's), then each member gets its
initial state on its reference (the flat state at t = 0, as PARAM_SET delivers it), the wind on
or off with WIND_SEED = seed + i, the ground contact off (as the single-vehicle line and circle),
and is reset. Only the parameters whose value changes are set; `changed` keeps what they held
before, for a shared fleet's restore.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vehicle import Params
from wire import params as wire_params
from wire.controls import controls_from_volts

from ..client import SitlError
from ..control.interface import ControllerError, checked_volts
from ..flight import SCENARIO_SET
from ..openloop.flatness import flat_state
from .formation import Formation

REFERENCE_CHUNK_FRAMES = 200
"""The members' references are computed this many frames at a time (memory: 15 N floats a frame)."""
SEED_MAX = int(wire_params.BY_NAME["WIND_SEED"].hi)


@dataclass(frozen=True)
class SwarmFlight:
    """What a swarm flew: local positions (K' + 1, 3, N), ENU, m, of t_0..t_K'; the references
    at the same times; the members' offsets (N, 2) north, east; wall and CPU seconds of the
    frames (setup excluded); `error`: why it stopped early, or None."""

    t_s: np.ndarray
    pos_local_enu_m: np.ndarray
    reference_local_enu_m: np.ndarray
    offsets_ne_m: np.ndarray
    wall_s: float
    cpu_s: float
    error: str | None

    @property
    def pos_world_enu_m(self) -> np.ndarray:
        """(K' + 1, 3, N): local plus each member's offset."""
        return _to_world(self.pos_local_enu_m, self.offsets_ne_m)

    @property
    def reference_world_enu_m(self) -> np.ndarray:
        return _to_world(self.reference_local_enu_m, self.offsets_ne_m)

    @property
    def real_time_factor(self) -> float:
        return float(self.t_s[-1] / self.wall_s) if self.wall_s > 0 else float("inf")


def _to_world(local: np.ndarray, offsets_ne_m: np.ndarray) -> np.ndarray:
    out = local.copy()
    out[:, 0] += offsets_ne_m[:, 1]
    out[:, 1] += offsets_ne_m[:, 0]
    return out


def held_vehicle(link) -> tuple[Params, dict[str, np.ndarray]]:
    """(the vehicle member 0 holds, every parameter each member holds); SitlError if the members
    hold different vehicles (a model or wind parameter differs)."""
    held = link.get_params(wire_params.BY_NAME)
    params = Params()
    for name, v in held.items():
        if name.startswith("INIT_") or name in SCENARIO_SET:
            continue
        if not np.all(v == v[0]):
            i = int(np.argmax(v != v[0]))
            raise SitlError(f"the members hold different vehicles: {link.name(i)} has {name} = {v[i]:g}, member 0 "
                            f"{v[0]:g} (a swarm flies one vehicle with one controller)")
        params = wire_params.with_value(params, name, wire_params.from_float32(float(v[0])))
    return params, held


def start_values(formation: Formation, params: Params, wind: bool, seed: int) -> dict[str, np.ndarray]:
    """{name: (N,)} the INIT_* and scenario parameters of every member: on its reference at t = 0."""
    d = formation.local(formation.reference.derivatives([0.0]))[:, 0]      # (5, 3, N)

    class _Starts:  # the members' t = 0 as N rows of one reference: flat_state is row by row
        @staticmethod
        def derivatives(_t):
            return d.transpose(0, 2, 1)

    flat = flat_state(_Starts, params, np.zeros(formation.n))
    out = {}
    for i in range(formation.n):
        p = params.replace("initial", pos_enu_m=wire_params.as_param_set(flat.pos_enu_m[i]),
                           vel_enu_mps=wire_params.as_param_set(flat.vel_enu_mps[i]),
                           euler_rad=wire_params.as_param_set(flat.euler_rad[i]),
                           rates_radps_flu=wire_params.as_param_set(flat.rates_radps_flu[i]),
                           rotor_radps=wire_params.as_param_set(flat.rotor_radps[i]))
        p = p.replace("wind", enabled=wind, seed=(seed + i) % (SEED_MAX + 1)).replace("ground", enabled=False)
        for name, v in wire_params.values(p).items():
            if name.startswith("INIT_") or name in SCENARIO_SET:
                out.setdefault(name, np.empty(formation.n))[i] = v
    return out


def fly(formation: Formation, link, controller_cls, wind: bool, seed: int, frames: int | None = None,
        changed: dict | None = None, progress=None, mark=None) -> SwarmFlight:
    """Set up and fly every member of `formation` through `link` (a
    gcs_scripts.swarm.groups.GroupedLink) with a controller_cls(vehicle held) per group of
    members; `frames`: only the first so many. A frame: for each group in turn, its bundles
    collected, its controller run, its commands sent (the SITL integrates one group while the
    next is controlled); a member's bits are those of one group of all. `changed`, if given,
    receives {name: (N,) value before} of what was set; progress() is called after each frame;
    mark("start") and mark("stop"), if given, just before the first frame and after the last (a
    benchmark's meters)."""
    link.connect()
    params, held = held_vehicle(link)
    params = params.replace("wind", enabled=wind, seed=seed).replace("ground", enabled=False)
    dt_s = params.integration.dt_s
    dt_us = round(dt_s * 1e6)
    n_frames = round(formation.reference.duration_s / dt_s)
    n_frames = n_frames if frames is None else max(1, min(frames, n_frames))
    t_s = np.arange(n_frames + 1) * dt_us * 1e-6
    flat_state(formation.reference, params, t_s[:-1])          # LimitError if the reference asks too much
    wanted = start_values(formation, params, wind, seed)
    setting = {name: v for name, v in wanted.items() if not np.array_equal(np.float32(v), np.float32(held[name]))}
    if changed is not None:
        changed.update({name: held[name] for name in setting})
    link.set_params(setting)
    states = link.reset()

    groups = list(zip(link.slices, link.links, (controller_cls(params) for _ in link.slices)))
    for _, _, controller in groups:
        controller.reset()
    a = params.airframe
    rotors = a.rotor_count
    pos = np.empty((n_frames + 1, 3, formation.n))
    for s, state in zip(link.slices, states):
        pos[0, :, s] = state.pos_enu_m
    out = [None] * len(groups)          # per group, the frame whose bundles it awaits (sent, not collected)
    error, k = None, 0
    if mark:
        mark("start")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for chunk in range(0, n_frames, REFERENCE_CHUNK_FRAMES):
        refs = formation.flat_outputs(t_s[chunk:min(n_frames, chunk + REFERENCE_CHUNK_FRAMES)], link.slices)
        for j, group_refs in enumerate(refs):
            k = chunk + j
            for g, ((s, member_link, controller), ref) in enumerate(zip(groups, group_refs)):
                if out[g] is not None:
                    states[g] = member_link.collect()
                    pos[out[g], :, s] = states[g].pos_enu_m
                    out[g] = None
                try:
                    volts = checked_volts(controller.update(float(t_s[k]), states[g], ref), k, float(t_s[k]),
                                          s.stop - s.start, rotors)
                except ControllerError as e:
                    error = str(e)
                    break
                member_link.send(controls_from_volts(np.array(volts), a), dt_us)
                out[g] = k + 1
            if error:
                break
            if progress:
                progress()
        if error:
            break
    else:
        k = n_frames
    for g, (s, member_link, _) in enumerate(groups):   # the last frame's bundles (after an error: frame k's)
        if out[g] is not None:
            pos[out[g], :, s] = member_link.collect().pos_enu_m
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    if mark:
        mark("stop")
    reference = formation.local(formation.reference.derivatives(t_s[:k + 1]))[0]
    return SwarmFlight(t_s[:k + 1], pos[:k + 1], reference, formation.offsets_ne_m, wall, cpu, error)
