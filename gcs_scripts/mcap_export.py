"""A flown History as an MCAP file beside its CSV (`--mcap`; docs/ros2.md): /clock, NS/odom,
NS/pose, /tf and NS/motors of every frame, as the SITL's `--ros2` publishes them (wire.ros2_messages),
so that Foxglove and PlotJuggler open the run as a ROS 2 recording."""
from __future__ import annotations

from vehicle import frames
from wire.mcap_writer import write_states

from .flight import History


class _Row:
    """Frame k of a History, with the views wire.ros2_messages.Builder reads."""

    def __init__(self, h: History, k: int):
        self.t_us = round(float(h.t_s[k]) * 1e6)
        self.pos_enu_m = h.pos_enu_m[k]
        self.vel_enu_mps = h.vel_enu_mps[k]
        self.quat_wxyz_enu_flu = frames.euler_to_quat(*map(float, h.euler_rad[k]))
        self.rates_radps_flu = h.rates_radps_flu[k]
        self.rotor_radps = h.rotor_radps[k]
        self.volts_v = h.volts_v[k]


def write_history(path: str, h: History, sysid: int) -> int:
    """Writes the MCAP file of `h` in the namespace /quadsitl/vehicle<sysid>; the number of messages."""
    with open(path, "wb") as f:
        return write_states(f, f"/quadsitl/vehicle{sysid}", (_Row(h, k) for k in range(len(h.t_s))))
