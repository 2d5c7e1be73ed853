"""Flights through a SITL for identification: the excitation (recorded as a tlog) and the replay of
a log's commands on another vehicle (the round trip of docs/identification.md section 5).

The SITL started here records its own --tlog; a SITL given with --connect is recorded by the
client (`RecordingClient`: every frame it sends and every one it parses, MAVProxy's tlog format).
Only INIT_* (and WIND_ENABLE when asked) are set: the vehicle's other parameters are what is
being identified and stay as the SITL holds them.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from vehicle import Params, frames
from wire import params as wire_params
from wire.controls import controls_from_volts
from wire.tlog import record

from ..client import LockstepClient
from ..control.interface import checked_volts
from .excitation import Excitation, ExcitationController, initial_params
from .log import Log


class RecordingClient(LockstepClient):
    """A LockstepClient writing every MAVLink frame in and out to a tlog (wire.tlog's format),
    through the client's on_frame hook."""

    def __init__(self, address: str, tlog: Path, **kw):
        super().__init__(address, on_frame=self._record, **kw)
        self._tlog = open(tlog, "wb")

    def _record(self, frame: bytes) -> None:
        self._tlog.write(record(frame, time.time()))

    def close(self) -> None:
        self._tlog.close()
        super().close()


def set_initial(client, params: Params) -> None:
    """INIT_* of params on the SITL."""
    for name, value in wire_params.values(params).items():
        if name.startswith("INIT_"):
            client.set_param(name, value)


def fly_excitation(client, believed: Params, excitation: Excitation = Excitation(), wind: bool = False) -> dict:
    """Reset at 2 m and fly the excitation; returns its envelope (max tilt [deg], altitude range [m])."""
    start = initial_params(believed)
    set_initial(client, start)
    if wind:
        client.set_param("WIND_ENABLE", 1.0)
    controller = ExcitationController(start, excitation)
    controller.reset()
    state = client.reset()
    tilt, z = [], []
    for k in range(excitation.n_frames):
        t_s = k * excitation.dt_s
        volts = checked_volts(controller.update(t_s, state), k, t_s, None, believed.airframe.rotor_count)
        state = client.step_controls(controls_from_volts(volts, believed.airframe))
        w, x, y, _ = state.quat_wxyz_enu_flu
        tilt.append(np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1, 1))))
        z.append(state.pos_enu_m[2])
    return {"max_tilt_deg": float(max(tilt)), "altitude_m": (float(min(z)), float(max(z)))}


def replay(client, log: Log) -> dict:
    """Fly the commands of the log's first segment again from its first state; returns the position
    difference to the log [m] (max over the first 1, 2 and 5 s and over the segment) and the times."""
    seg = log.segments[0]
    euler = frames.quat_to_euler(tuple(seg.quat_wxyz[0]))
    init = {**{f"INIT_{a}": v for a, v in zip("XYZ", seg.pos_enu_m[0])},
            **{f"INIT_V{a}": v for a, v in zip("XYZ", seg.vel_enu_mps[0])},
            **{f"INIT_{a}": float(v) for a, v in zip(("ROLL", "PITCH", "YAW"), euler)},
            **{f"INIT_{a}": v for a, v in zip("PQR", seg.rates_flu[0])},
            **{f"INIT_W{i + 1}": v for i, v in enumerate(seg.rotor_radps[0])}}
    for name, value in init.items():
        client.set_param(name, float(value))
    state = client.reset()
    err = [float(np.linalg.norm(np.subtract(state.pos_enu_m, seg.pos_enu_m[0])))]
    for k, t_us in enumerate(seg.t_us[:-1]):
        if int(t_us) not in log.controls:
            break
        state = client.step_controls(np.array(log.controls[int(t_us)], dtype=np.float32))
        err.append(float(np.linalg.norm(np.subtract(state.pos_enu_m, seg.pos_enu_m[k + 1]))))
    err = np.array(err)
    n = lambda s: max(1, min(len(err), round(s / log.dt_s) + 1))
    return {"frames": len(err) - 1, **{f"max_{s}s_m": float(err[:n(s)].max()) for s in (1, 2, 5)},
            "max_m": float(err.max())}
