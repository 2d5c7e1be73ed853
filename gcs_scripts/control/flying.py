"""Flying a mission closed loop: through a SITL over MAVLink, or offline on vehicle.Simulation
(one vehicle, or a batch of N for the Monte Carlo), with the same controller object.

Frame k: the controller gets the state of t_k (of t_(k - delay) with `delay_frames`), the
FlatOutput at t_k, and returns one voltage per rotor; they travel as float32 controls (wire.controls),
and the vehicle applies what the SITL would. Offline, `wire_state=True` hands the controller the
state as it arrives over MAVLink (float32, through NED/FRD and back with vehicle.frames), so a
batch member flies what the SITL flies. A ControllerError stops the flight; what was flown up to
it is kept (`Flown.error` says why).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle import Simulation, frames
from wire.controls import controls_from_volts, volts_from_controls

from ..client import State
from ..flight import History, apply_plan_params, sim_row, state_row
from .interface import ControllerError, checked_volts
from .missions import Mission


@dataclass(frozen=True)
class Flown:
    """What a closed-loop flight produced, frames 0..K' (K' = K unless an error stopped it)."""

    pos_enu_m: np.ndarray      # (K' + 1, 3[, N])
    vel_enu_mps: np.ndarray    # (K' + 1, 3[, N])
    quat_wxyz: np.ndarray      # (K' + 1, 4[, N]) ENU/FLU
    wanted_v: np.ndarray       # (K', rotors[, N]) the voltages the controller asked for
    history: History | None    # every field, one vehicle only
    error: str | None = None
    rotor_radps: np.ndarray | None = None   # (K' + 1, rotors[, N]) rotor speeds, rad/s


def _wire_state(sim: Simulation) -> State:
    """The state as a MAVLink client receives it: float32 in NED/FRD, back to ENU/FLU in float64."""
    f32 = lambda v: tuple(np.float32(c).astype(float) if sim.n else float(np.float32(c)) for c in v)
    return State(sim.t_us, frames.ned_to_enu(f32(frames.enu_to_ned(sim.pos_enu_m))),
                 frames.ned_to_enu(f32(frames.enu_to_ned(sim.vel_enu_mps))),
                 frames.quat_ned_frd_to_enu_flu(f32(frames.quat_enu_flu_to_ned_frd(sim.quat_wxyz_enu_flu))),
                 frames.frd_to_flu(f32(frames.flu_to_frd(sim.rates_radps_flu))),
                 f32(sim.volts_v), f32(sim.rotor_radps))


def exact_state(sim: Simulation) -> State:
    """The simulation's state as a client State, exactly (float64, ENU/FLU)."""
    return State(sim.t_us, sim.pos_enu_m, sim.vel_enu_mps, sim.quat_wxyz_enu_flu, sim.rates_radps_flu,
                 sim.volts_v, sim.rotor_radps)


class _Driver:
    """The per-frame exchange with the controller, shared by both ways of flying."""

    def __init__(self, mission: Mission, controller, n: int | None, delay_frames: int):
        self.mission, self.controller, self.n, self.delay = mission, controller, n, delay_frames
        self.flat = mission.flat_outputs()
        self.off = mission.motors_off_frame
        self.airframe = mission.params.airframe
        self.rotors = self.airframe.rotor_count
        self.seen: list[State] = []
        controller.reset()

    def controls(self, k: int, state: State):
        """(controls as float32 (rotors[, N]), wanted voltages) for frame k, the state of t_k given."""
        self.seen.append(state)
        if len(self.seen) > self.delay + 1:
            self.seen.pop(0)              # seen[0] is now the state of t_(k - delay), or t_0
        if self.off is not None and k >= self.off:
            off = self.airframe.vmin_v if self.n is None else np.full(self.n, self.airframe.vmin_v)
            wanted = (off,) * self.rotors
        else:
            t_s = k * self.mission.params.integration.dt_s
            raw = self.controller.update(t_s, self.seen[0], self.flat[k])
            wanted = checked_volts(raw, k, t_s, self.n, self.rotors)
        return controls_from_volts(np.array(wanted), self.airframe), wanted


def fly_mission_offline(mission: Mission, controller, seeds=None, delay_frames: int = 0, wire_state: bool = False,
                progress=None, faults=()) -> Flown:
    """Fly on vehicle.Simulation: one vehicle (seeds None; wind seed of mission.params) or one per seed;
    `faults`: the vehicle's fault timeline (vehicle.faults.Fault records, docs/faults.md)."""
    n = None if seeds is None else len(seeds)
    sim = (Simulation(mission.params, faults=faults) if n is None
           else Simulation(mission.params, n=n, seeds=[int(s) for s in seeds], faults=faults))
    observe = _wire_state if wire_state else exact_state
    driver = _Driver(mission, controller, n, delay_frames)
    pos, vel, quat, wanted, rows, error = [sim.pos_enu_m], [sim.vel_enu_mps], [sim.quat_wxyz_enu_flu], [], [], None
    rotors = [sim.rotor_radps]
    if n is None:
        rows.append(sim_row(sim))
    for k in range(mission.n_frames):
        try:
            controls, w = driver.controls(k, observe(sim))
        except ControllerError as e:
            error = str(e)
            break
        volts = volts_from_controls(controls, mission.params.airframe)
        sim.step(tuple(float(v) for v in volts) if n is None else tuple(volts))
        pos.append(sim.pos_enu_m), vel.append(sim.vel_enu_mps), quat.append(sim.quat_wxyz_enu_flu), wanted.append(w)
        rotors.append(sim.rotor_radps)
        if n is None:
            rows.append(sim_row(sim))
        if progress:
            progress()
    shape = (len(wanted), driver.rotors, *(() if n is None else (n,)))
    return Flown(np.array(pos), np.array(vel), np.array(quat), np.array(wanted).reshape(shape),
                 History.from_rows(rows) if n is None else None, error, np.array(rotors))


def fly_mission_mavlink(mission: Mission, controller, client, delay_frames: int = 0, progress=None) -> Flown:
    """Fly through the SITL behind a connected gcs_scripts.client.LockstepClient, in lock step."""
    apply_plan_params(mission.params, client)
    state = client.reset()
    driver = _Driver(mission, controller, None, delay_frames)
    rows, quat, wanted, error = [state_row(state)], [state.quat_wxyz_enu_flu], [], None
    for k in range(mission.n_frames):
        try:
            controls, w = driver.controls(k, state)
        except ControllerError as e:
            error = str(e)
            break
        state = client.step_controls(controls)
        rows.append(state_row(state)), quat.append(state.quat_wxyz_enu_flu), wanted.append(w)
        if progress:
            progress()
    h = History.from_rows(rows)
    return Flown(h.pos_enu_m, h.vel_enu_mps, np.array(quat), np.array(wanted).reshape(-1, driver.rotors), h, error,
                 h.rotor_radps)
