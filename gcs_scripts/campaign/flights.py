"""Flying a chunk of a campaign's flights on the batch core (vehicle.Simulation with n = N).

A chunk is the flights lo..hi-1; those of one cell share their parameters and fly as one batch,
member j with its own wind seed. Open loop: the plan's commands (computed once, by the flatness
feedforward on the nominal vehicle) drive every member, as gcs_scripts.montecarlo does. Closed
loop: one controller object over the batch, on the model it believes, as
gcs_scripts.montecarlo.run_closed_loop does (gcs_scripts.control.flying.fly_mission_offline). A controller
error stops a batch, so such a batch is flown again one flight at a time: the flight that failed
is marked (crashed, its error), the others fly whole, and no flight's row depends on its chunk.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from vehicle import Params, Simulation

from ..openloop import scenarios
from ..control import flying, loader, missions
from ..references import Takeoff
from . import grid, measures
from .spec import Spec


@dataclass(frozen=True)
class Setup:
    """What every flight of a spec shares: the plan (open loop) or the mission and the controller's
    model (closed loop), and the flight's parameters before the axes set theirs."""

    base: Params
    reference_enu_m: np.ndarray     # (K + 1, 3) p_ref(t_k), m, ENU
    plan: object | None             # gcs_scripts.openloop.schedule.Schedule, open loop
    mission: missions.Mission | None
    believed: Params | None

    @property
    def tilt_frames(self) -> int | None:
        return None if self.mission is None else self.mission.motors_off_frame


@functools.lru_cache(maxsize=4)
def setup(spec: Spec) -> Setup:
    """The Setup of spec (built once per process); flatness.LimitError if the nominal vehicle cannot
    fly the reference."""
    nominal = spec.nominal
    ref = spec.reference if spec.reference is not None else (
        missions.TAKEOFF if spec.scenario == "takeoff" else scenarios.REFERENCES[spec.scenario])
    if isinstance(ref, Takeoff):
        dt = nominal.integration.dt_s
        mission = missions.Mission(spec.scenario, nominal, ref, round(ref.duration_s / dt),
                                   round((ref.land_start_s + ref.land_s) / dt))
        plan = None
    else:
        plan = scenarios.reference_plan(spec.scenario, ref, nominal)
        mission = missions.Mission(spec.scenario, plan.params, ref, plan.n_frames, None)
    if spec.frames is not None:
        plan = None if plan is None else plan.shortened(spec.frames)
        mission = mission.shortened(spec.frames)
    if spec.loop == "open":
        return Setup(plan.params, plan.reference_enu_m, plan, None, None)
    believed = loader.believed_params(None, mission.params) if spec.believed is None else spec.believed
    mission.check_limits(believed)
    return Setup(mission.params, mission.reference_enu_m, None, mission, believed)


def fly_chunk(spec: Spec, lo: int, hi: int) -> dict[str, np.ndarray]:
    """The rows of flights lo..hi-1: {column: (hi - lo,) array}, the columns of store.schema(spec)."""
    s = setup(spec)
    flights = np.arange(lo, hi, dtype=np.int64)
    seeds = grid.flight_seeds(spec, flights)
    cells = flights // spec.per_cell
    parts = []
    for cell in np.unique(cells):
        member = cells == cell
        params = grid.cell_params(spec, s.base, int(cell))
        parts.append(_fly_cell(spec, s, params, seeds[member]))
    rows = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    rows.update(flight=flights, cell=cells, replicate=flights % spec.per_cell, seed=seeds)
    values = np.array([grid.cell_values(spec, int(c)) for c in cells], dtype=float).reshape(len(flights), -1)
    for i, axis in enumerate(spec.axes):
        rows[axis.name] = values[:, i]
    return rows


def _fly_cell(spec: Spec, s: Setup, params: Params, seeds: np.ndarray) -> dict[str, np.ndarray]:
    """{metric: (n,), "error": (n,) str} of one cell's flights with these wind seeds."""
    if s.plan is not None:
        return _fly_open(spec, s, params, seeds).result([""] * len(seeds))
    flown = _fly_closed(spec, s, params, seeds)
    if not flown.error:
        return _measured(spec, s, params, flown).result([""] * len(seeds))
    parts = []  # one member's failure stopped them all: fly each alone
    for j in range(len(seeds)):
        f = _fly_closed(spec, s, params, seeds[j:j + 1])
        parts.append(_measured(spec, s, params, f).result([f.error or ""]))
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _running(spec: Spec, s: Setup, params: Params, n: int) -> measures.Running:
    return measures.Running(spec, s.reference_enu_m, n, params.integration.dt_s, params.airframe.drag_coeff_d,
                            s.tilt_frames)


def _fly_open(spec: Spec, s: Setup, params: Params, seeds: np.ndarray) -> measures.Running:
    """The plan flown on params by a batch with these seeds, measured frame by frame."""
    sim = Simulation(params, n=len(seeds), seeds=[int(x) for x in seeds])
    m = _running(spec, s, params, len(seeds))
    m.add(sim.pos_enu_m, sim.quat_wxyz_enu_flu, sim.rotor_radps)
    with np.errstate(all="ignore"):  # a diverging member turns non-finite: it counts as crashed
        for volts in s.plan.volts_v():
            sim.step(tuple(float(v) for v in volts))
            m.add(sim.pos_enu_m, sim.quat_wxyz_enu_flu, sim.rotor_radps)
    return m


def _fly_closed(spec: Spec, s: Setup, params: Params, seeds: np.ndarray) -> flying.Flown:
    controller = loader.controller_class(spec.controller)(s.believed)
    mission = missions.Mission(s.mission.name, params, s.mission.reference, s.mission.n_frames,
                               s.mission.motors_off_frame)
    with np.errstate(all="ignore"):
        return flying.fly_mission_offline(mission, controller, seeds=seeds, wire_state=spec.wire_state)


def _measured(spec: Spec, s: Setup, params: Params, flown: flying.Flown) -> measures.Running:
    m = _running(spec, s, params, flown.pos_enu_m.shape[-1])
    m.add_history(flown.pos_enu_m, flown.quat_wxyz, flown.rotor_radps)
    return m
