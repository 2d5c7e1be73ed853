"""What a flight produced and what it needs of the SITL, open loop (gcs_scripts.openloop) or
closed loop (gcs_scripts.control.flying) alike.

`History` is what was flown, whichever way (offline with vehicle.Simulation, or through the SITL
with gcs_scripts.client). Row k of a history is the state at t_k = k dt, k = 0..K, in ENU/FLU;
`volts_v[k]` are the voltages of the frame that ended at t_k (Vmin at t_0), as the SITL's
ACTUATOR_OUTPUT_STATUS reports them. `apply_plan_params` sets up the SITL for a flight's
parameters; `wind_force_enu` is the paper's wind a flight meets.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle import Params, Simulation
from wire import params as wire_params
from vehicle.wind import WindField

from .client import SitlError


@dataclass(frozen=True)
class History:
    t_s: np.ndarray               # (K + 1,)
    pos_enu_m: np.ndarray         # (K + 1, 3)
    vel_enu_mps: np.ndarray       # (K + 1, 3)
    euler_rad: np.ndarray         # (K + 1, 3) roll, pitch, yaw (Z-Y-X)
    rates_radps_flu: np.ndarray   # (K + 1, 3)
    rotor_radps: np.ndarray       # (K + 1, rotors)
    volts_v: np.ndarray           # (K + 1, rotors)

    KINEMATIC_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "roll_rad", "pitch_rad", "yaw_rad",
                         "p_radps", "q_radps", "r_radps")

    @property
    def columns(self) -> tuple[str, ...]:
        """The names of table()'s columns: KINEMATIC_COLUMNS, then w1_radps.. and v1_v.., one per rotor."""
        n = self.rotor_radps.shape[1]
        return (*self.KINEMATIC_COLUMNS, *(f"w{i + 1}_radps" for i in range(n)), *(f"v{i + 1}_v" for i in range(n)))

    def table(self) -> np.ndarray:
        """(K + 1, 13 + 2 rotors) in the order of `columns`."""
        return np.column_stack([self.t_s, self.pos_enu_m, self.vel_enu_mps, self.euler_rad, self.rates_radps_flu,
                                self.rotor_radps, self.volts_v])

    @classmethod
    def from_rows(cls, rows) -> "History":
        """From rows (t, pos 3, vel 3, euler 3, rates 3, rotors n, volts n), one per t_k."""
        a = np.asarray(rows, dtype=float)
        n = (a.shape[1] - 13) // 2
        return cls(a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7:10], a[:, 10:13], a[:, 13:13 + n], a[:, 13 + n:13 + 2 * n])


def sim_row(sim: Simulation) -> tuple:
    """The history row of a single-vehicle Simulation's current state."""
    return (sim.t_s, *sim.pos_enu_m, *sim.vel_enu_mps, *sim.euler_rad, *sim.rates_radps_flu,
            *sim.rotor_radps, *sim.volts_v)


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
"""Besides INIT_*, the parameters a flight sets; the others it only checks (apply_plan_params)."""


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
