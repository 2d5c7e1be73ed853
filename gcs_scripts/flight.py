"""A planned flight (open-loop commands) and the time histories it produces.

`Plan` is what a scenario prescribes; `History` is what was flown, whichever way (offline here
with vehicle.Simulation, or through the SITL with gcs_scripts.client). Row k of a history is the
state at t_k = k dt, k = 0..K, in ENU/FLU; `volts_v[k]` are the voltages of the frame that ended
at t_k (Vmin at t_0), as the SITL's ACTUATOR_OUTPUT_STATUS reports them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vehicle import Params, Simulation
from wire import params as wire_params
from wire.controls import volts_from_controls
from vehicle.wind import WindField

from .client import SitlError


@dataclass(frozen=True)
class Plan:
    """Open-loop commands: frame k (t_k .. t_k + dt) is driven by controls[k] (float32, wire order)."""

    name: str
    params: Params                       # initial state and wind as they must be flown
    controls: np.ndarray                 # (K, 4) float32
    reference_enu_m: np.ndarray | None = None   # (K + 1, 3) p_ref(t_k), for tracking scenarios
    clamped_frames: int = 0              # frames of the full plan whose wanted voltage was clamped
    notes: dict = field(default_factory=dict)   # scenario-specific numbers for the verdict

    @property
    def n_frames(self) -> int:
        return len(self.controls)

    def shortened(self, n_frames: int) -> "Plan":
        """The same plan flown for its first n_frames >= 1 frames only (all of it if it is shorter)."""
        if n_frames < 1:
            raise ValueError(f"a plan needs at least one frame, not {n_frames}")
        ref = None if self.reference_enu_m is None else self.reference_enu_m[:n_frames + 1]
        return Plan(self.name, self.params, self.controls[:n_frames], ref, self.clamped_frames, self.notes)

    def volts_v(self) -> np.ndarray:
        """(K, 4) the voltages the controls apply, V."""
        return volts_from_controls(self.controls, self.params.airframe)


@dataclass(frozen=True)
class History:
    t_s: np.ndarray               # (K + 1,)
    pos_enu_m: np.ndarray         # (K + 1, 3)
    vel_enu_mps: np.ndarray       # (K + 1, 3)
    euler_rad: np.ndarray         # (K + 1, 3) roll, pitch, yaw (Z-Y-X)
    rates_radps_flu: np.ndarray   # (K + 1, 3)
    rotor_radps: np.ndarray       # (K + 1, 4)
    volts_v: np.ndarray           # (K + 1, 4)

    COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "roll_rad", "pitch_rad", "yaw_rad",
               "p_radps", "q_radps", "r_radps", "w1_radps", "w2_radps", "w3_radps", "w4_radps",
               "v1_v", "v2_v", "v3_v", "v4_v")

    def table(self) -> np.ndarray:
        """(K + 1, 21) in the order of COLUMNS."""
        return np.column_stack([self.t_s, self.pos_enu_m, self.vel_enu_mps, self.euler_rad, self.rates_radps_flu,
                                self.rotor_radps, self.volts_v])

    @classmethod
    def from_rows(cls, rows) -> "History":
        """From rows (t, pos 3, vel 3, euler 3, rates 3, rotors 4, volts 4), one per t_k."""
        a = np.asarray(rows, dtype=float)
        return cls(a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7:10], a[:, 10:13], a[:, 13:17], a[:, 17:21])


def sim_row(sim: Simulation) -> tuple:
    """The history row of a single-vehicle Simulation's current state."""
    return (sim.t_s, *sim.pos_enu_m, *sim.vel_enu_mps, *sim.euler_rad, *sim.rates_radps_flu,
            *sim.rotor_radps, *sim.volts_v)


def fly_offline(plan: Plan, progress=None) -> History:
    """Fly the plan on vehicle.Simulation directly (no SITL); `progress` is called once per frame."""
    sim = Simulation(plan.params)
    rows = [sim_row(sim)]
    for volts in plan.volts_v():
        sim.step(tuple(float(v) for v in volts))
        rows.append(sim_row(sim))
        if progress:
            progress()
    return History.from_rows(rows)


def wind_force_enu(params: Params, n_frames: int) -> np.ndarray:
    """(K + 1, 3) the wind force at the start of each frame, N, ENU: the realisation the vehicle
    meets (it depends on the seed only, never on the flight), regenerated as vehicle.wind does."""
    n = params.integration.substeps
    h = params.integration.dt_s / n
    wind = WindField(params.wind, h, np.random.default_rng(params.wind.seed))
    out = np.empty((n_frames + 1, 3))
    for k in range(n_frames + 1):
        out[k] = wind.force_enu(k * params.integration.dt_s)
        for _ in range(n):
            wind.advance()
    return out


SCENARIO_SET = ("WIND_ENABLE", "WIND_SEED", "SIM_GROUND")
"""Besides INIT_*, the parameters a scenario sets; the others it only checks (see fly_mavlink)."""


def fly_mavlink(plan: Plan, client, progress=None) -> History:
    """Fly the plan through a SITL with a connected gcs_scripts.client.LockstepClient.

    Sets INIT_* (the plan's initial state), WIND_ENABLE and WIND_SEED, checks that every other
    model and wind parameter the SITL holds equals the plan's (the commands invert that model;
    a different one raises client.SitlError), resets, then steps once per frame."""
    apply_plan_params(plan.params, client)
    rows = [state_row(client.reset())]
    for controls in plan.controls:
        rows.append(state_row(client.step_controls(controls)))
        if progress:
            progress()
    return History.from_rows(rows)


def apply_plan_params(params: Params, client) -> None:
    """Set INIT_* and SCENARIO_SET from params on the SITL behind client; check every other model
    and wind parameter equals params' (a mismatch is a client.SitlError naming it)."""
    for name, value in wire_params.values(params).items():
        if name.startswith("INIT_") or name in SCENARIO_SET:
            client.set_param(name, value)
        elif client.get_param(name) != float(np.float32(value)):
            raise SitlError(f"the SITL's {name} = {client.get_param(name):g} differs from the model the commands "
                            f"were computed for ({value:g}): give the scenario that vehicle's file (--params FILE) "
                            "or fly it --closed-loop (the controller is built for the vehicle the SITL holds)")


def held_params(client, base: Params | None = None) -> Params:
    """The vehicle the SITL behind client holds: every model and wind parameter read back over
    PARAM_REQUEST_READ onto `base` (the paper's by default); INIT_* stay base's (a scenario sets them)."""
    params = base or Params()
    for name in wire_params.values(params):
        if not name.startswith("INIT_"):
            params = wire_params.with_value(params, name, wire_params.from_float32(client.get_param(name)))
    return params


def state_row(s) -> tuple:
    """The history row of a client State."""
    return (s.t_s, *s.pos_enu_m, *s.vel_enu_mps, *s.euler_rad, *s.rates_radps_flu, *s.rotor_radps, *s.volts_v)
