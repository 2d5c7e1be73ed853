"""Flight modes by role, as each autopilot numbers its HEARTBEAT custom_mode.

PX4 packs custom_mode as main_mode << 16 | sub_mode << 24 (px4_custom_mode.h); ArduCopter uses
its mode numbers as they are (ArduCopter/mode.h).
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

PX4, ARDUPILOT = mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
NAMES = {PX4: "PX4", ARDUPILOT: "ArduPilot"}


def _px4(main: int, sub: int = 0) -> int:
    return main << 16 | sub << 24


MODES = {
    PX4: {"hold": _px4(4, 3), "mission": _px4(4, 4), "offboard": _px4(6), "land": _px4(4, 6),
          "takeoff": _px4(4, 2), "position": _px4(3)},
    ARDUPILOT: {"hold": 5, "mission": 3, "offboard": 4, "land": 9, "takeoff": 4, "position": 5},
}
"""Role -> custom_mode: hold (PX4 AUTO.LOITER, ArduCopter LOITER), mission (AUTO.MISSION, AUTO),
offboard (OFFBOARD, GUIDED), land (AUTO.LAND, LAND), takeoff (AUTO.TAKEOFF, GUIDED: ArduCopter
takes off by command in GUIDED), position (POSCTL, LOITER)."""


def custom_mode(autopilot: int, role: str) -> int:
    """The custom_mode of `role` on `autopilot` (a MAV_AUTOPILOT); ValueError for another autopilot."""
    if autopilot not in MODES:
        raise ValueError(f"autopilot MAV_AUTOPILOT {autopilot} is neither PX4 nor ArduPilot: its modes are unknown")
    return MODES[autopilot][role]
