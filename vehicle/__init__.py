"""The quadrotor dynamics core: parameters, frames, mixer, state layout, model, wind, RK4 and a batch simulation.

Pure and I/O-free (beyond reading a parameter file on request); imports nothing else of the project.
"""
from .params import (Airframe, Ground, InitialState, Integration, ParamError, Params, Wind, PAPER_TOML,
                     hover_rotor_speed_radps, hover_voltage_v, load_params, params_from_dict)
from .simulation import Simulation
from .state import StateLayout, initial_state, state_layout

__all__ = ["Airframe", "Ground", "InitialState", "Integration", "ParamError", "Params", "Wind", "PAPER_TOML",
           "hover_rotor_speed_radps", "hover_voltage_v", "load_params", "params_from_dict", "Simulation",
           "StateLayout", "initial_state", "state_layout"]
