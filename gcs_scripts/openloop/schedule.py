"""A schedule of open-loop commands, and flying it: offline on vehicle.Simulation, or through the
SITL with gcs_scripts.client. Either way it gives a gcs_scripts.flight.History.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vehicle import Params, Simulation
from wire.controls import volts_from_controls

from ..flight import History, apply_plan_params, sim_row, state_row


@dataclass(frozen=True)
class Schedule:
    """Open-loop commands: frame k (t_k .. t_k + dt) is driven by controls[k] (float32, wire order)."""

    name: str
    params: Params                       # initial state and wind as they must be flown
    controls: np.ndarray                 # (K, rotors) float32
    reference_enu_m: np.ndarray | None = None   # (K + 1, 3) p_ref(t_k), for tracking scenarios
    clamped_frames: int = 0              # frames of the full schedule whose wanted voltage was clamped
    notes: dict = field(default_factory=dict)   # scenario-specific numbers for the verdict

    @property
    def n_frames(self) -> int:
        return len(self.controls)

    def shortened(self, n_frames: int) -> "Schedule":
        """The same schedule flown for its first n_frames >= 1 frames only (all of it if it is shorter)."""
        if n_frames < 1:
            raise ValueError(f"a schedule needs at least one frame, not {n_frames}")
        ref = None if self.reference_enu_m is None else self.reference_enu_m[:n_frames + 1]
        return Schedule(self.name, self.params, self.controls[:n_frames], ref, self.clamped_frames, self.notes)

    def volts_v(self) -> np.ndarray:
        """(K, rotors) the voltages the controls apply, V."""
        return volts_from_controls(self.controls, self.params.airframe)


def fly_schedule_offline(schedule: Schedule, progress=None) -> History:
    """Fly the schedule on vehicle.Simulation directly (no SITL); `progress` is called once per frame."""
    sim = Simulation(schedule.params)
    rows = [sim_row(sim)]
    for volts in schedule.volts_v():
        sim.step(tuple(float(v) for v in volts))
        rows.append(sim_row(sim))
        if progress:
            progress()
    return History.from_rows(rows)


def fly_schedule_mavlink(schedule: Schedule, client, progress=None) -> History:
    """Fly the schedule through a SITL with a connected gcs_scripts.client.LockstepClient.

    Sets INIT_* (the schedule's initial state), WIND_ENABLE and WIND_SEED, checks that every other
    model and wind parameter the SITL holds equals the schedule's (the commands invert that model;
    a different one raises client.SitlError), resets, then steps once per frame."""
    apply_plan_params(schedule.params, client)
    rows = [state_row(client.reset())]
    for controls in schedule.controls:
        rows.append(state_row(client.step_controls(controls)))
        if progress:
            progress()
    return History.from_rows(rows)
