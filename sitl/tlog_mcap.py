"""A telemetry log (.tlog) as an MCAP recording of ROS 2 topics (`python -m sitl.record --from-tlog`).

Each HIL_STATE_QUATERNION (the last message of a lock-step frame's bundle, time_usec the frame's
simulated time) gives /clock, NS/odom, NS/pose and /tf of that time, from the bundle's latest
LOCAL_POSITION_NED (position m and velocity m/s, NED -> ENU) and the HIL_STATE_QUATERNION's own
attitude (NED/FRD -> ENU/FLU) and rates (FRD -> FLU): as the SITL would have published them, to
float32 precision for position and velocity (MAVLink's). log_time is the simulated time.
"""
from __future__ import annotations

from vehicle import frames
from wire.mcap_writer import write_states

TOPICS = ("clock", "odom", "pose", "tf")


class _State:
    """The views wire.ros2_messages.Builder reads, from MAVLink messages."""

    def __init__(self, local, hil):
        self.t_us = hil.time_usec
        self.pos_enu_m = frames.ned_to_enu((local.x, local.y, local.z))
        self.vel_enu_mps = frames.ned_to_enu((local.vx, local.vy, local.vz))
        self.quat_wxyz_enu_flu = frames.quat_ned_frd_to_enu_flu(tuple(hil.attitude_quaternion))
        self.rates_radps_flu = frames.frd_to_flu((hil.rollspeed, hil.pitchspeed, hil.yawspeed))


def _states(log):
    local = None
    while True:
        msg = log.recv_match(type=["LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"])
        if msg is None:
            return
        if msg.get_type() == "LOCAL_POSITION_NED":
            local = msg
        elif local is not None:
            yield _State(local, msg)


def convert(tlog_path: str, mcap_path: str, namespace: str) -> int:
    """Writes the MCAP file; returns the number of messages. ValueError for a file that is not a
    readable tlog or has no lock-step frames."""
    from pymavlink import mavutil

    try:
        log = mavutil.mavlink_connection(tlog_path, dialect="common")
    except OSError as e:
        raise ValueError(f"{tlog_path}: {e.strerror or e}") from None
    try:
        with open(mcap_path, "wb") as f:
            count = write_states(f, namespace, _states(log), TOPICS)
    finally:
        log.close()
    if count == 0:
        raise ValueError(f"{tlog_path}: no LOCAL_POSITION_NED and HIL_STATE_QUATERNION frames to convert")
    return count
