"""The controller interface: what a closed-loop controller is given and must return.

A controller is an object built as `Class(params)` from the vehicle parameters it believes
(vehicle.Params; the truth the SITL flies may differ) with two methods:

    reset()                               before a flight
    update(t_s, state, reference)         once per frame -> one motor voltage per rotor, V

`t_s` is the start of the frame to command (t_k = k dt); the voltages are held over it. `state` is a
gcs_scripts.client.State (world ENU, body FLU, at `state.t_us`: t_k, or earlier when the driver
lags) whose fields are floats for one vehicle or (N,) numpy arrays for a batch of N. `reference`
is the FlatOutput at t_s, shared by every vehicle of a batch. The voltages, one per rotor of the
airframe (`Airframe.rotor_count`: four for the plus and X frames), come back in wire order as
floats (one vehicle) or (N,) arrays; the vehicle clamps them to [Vmin, Vmax].
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

class ControllerError(ValueError):
    """A controller returned something that cannot be flown; the message names the frame."""


@dataclass(frozen=True)
class FlatOutput:
    """The flat output at one time: position and its derivatives up to the snap (ENU), yaw (Z-Y-X,
    ENU/FLU) and its first two derivatives."""

    pos_enu_m: tuple[float, float, float]
    vel_enu_mps: tuple[float, float, float]
    acc_enu_mps2: tuple[float, float, float]
    jerk_enu_mps3: tuple[float, float, float]
    snap_enu_mps4: tuple[float, float, float]
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0
    yaw_acc_radps2: float = 0.0


class Controller(Protocol):
    def reset(self) -> None: ...

    def update(self, t_s: float, state, reference: FlatOutput): ...


def checked_volts(volts, k: int, t_s: float, n: int | None, rotors: int) -> tuple:
    """The controller's answer for frame k as a tuple of `rotors` finite floats (n None) or (n,)
    arrays; ControllerError naming the frame otherwise."""
    if n is None and type(volts) in (tuple, list) and len(volts) == rotors \
            and all(type(v) is float and math.isfinite(v) for v in volts):
        return tuple(volts)              # one vehicle answering floats: no numpy on scalars
    if n is not None and type(volts) in (tuple, list) and len(volts) == rotors \
            and all(type(v) is np.ndarray and v.shape == (n,) and v.dtype == np.float64 for v in volts):
        rows = np.stack(volts)           # a batch answering float arrays: one check for all
        if np.isfinite(rows).all():
            return tuple(rows)
    where = f"at frame {k} (t = {t_s:.2f} s)"
    try:
        parts = [np.asarray(v, dtype=float) for v in volts]
    except (TypeError, ValueError):
        raise ControllerError(f"the controller returned {type(volts).__name__} {where}, "
                              f"not {rotors} voltages") from None
    shape = () if n is None else (n,)
    if len(parts) != rotors or any(p.shape not in {(), shape} for p in parts):
        got = [p.shape for p in parts]
        raise ControllerError(f"the controller returned voltages of shapes {got} {where}, expected "
                              f"{rotors} of shape {shape or 'scalar'}")
    if not all(np.all(np.isfinite(p)) for p in parts):
        raise ControllerError(f"the controller returned a non-finite voltage {where}: {volts}")
    if n is None:
        return tuple(float(p) for p in parts)
    return tuple(np.broadcast_to(p, shape).astype(float) for p in parts)
