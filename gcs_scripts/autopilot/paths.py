"""The paper's line and circle (gcs_scripts.references) as an autopilot flies them.

As a mission: take-off to the start's altitude, the first waypoint at the start (held
START_HOLD_S: PX4 counts a take-off reached 0.8 m below its altitude), then waypoints
along the path at `spacing_m`, each after a MAV_CMD_DO_CHANGE_SPEED to the reference's mean speed
over that segment, then land. Each waypoint carries its own acceptance radius (param2, half the
spacing: PX4's default of 2 m would count a dozen of them reached at once; ArduCopter ignores it),
and the DO command is in MAV_FRAME_MISSION, as the mission protocol asks for an item without a
position (PX4 refuses any other frame with MAV_MISSION_UNSUPPORTED). Positions are the scenario's
ENU metres from home, turned to NED (vehicle.frames) and to latitude/longitude on a flat earth
about home (WGS-84 radius; exact to micrometres over these few metres).

As an offboard trajectory: SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED: the autopilot's
origin, which both autopilots put at home) with position, velocity and acceleration of p_ref(t)
and the heading held before the stream.
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from vehicle import frames

from ..openloop.scenarios import REFERENCES
from .mission import Item

EARTH_RADIUS_M = 6378137.0
START_HOLD_S = 3.0
"""How long the vehicle holds the start point before the path (the mission's first waypoint, the
offboard trajectory's t < 0): the take-off's overshoot settles first."""
MIN_SPEED_MPS = 0.1
"""The slowest segment speed asked (the smoothstep starts and ends at rest)."""
USE_POS_VEL_ACC_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
"""SET_POSITION_TARGET_LOCAL_NED type_mask: position, velocity, acceleration and yaw used, yaw rate
not (without a yaw PX4 holds whatever heading it has at each setpoint, and drifts)."""


def ned_to_latlon(home, ned_m) -> tuple[float, float, float]:
    """(lat deg, lon deg, height m above home) of a NED offset (m) from home = (lat, lon, ...)."""
    lat0 = math.radians(home[0])
    n, e, d = (float(v) for v in ned_m)
    return (home[0] + math.degrees(n / EARTH_RADIUS_M),
            home[1] + math.degrees(e / (EARTH_RADIUS_M * math.cos(lat0))), -d)


def latlon_to_ned(home, lat_deg: float, lon_deg: float, height_m: float) -> np.ndarray:
    """The inverse of ned_to_latlon: NED metres from home."""
    lat0 = math.radians(home[0])
    return np.array([math.radians(lat_deg - home[0]) * EARTH_RADIUS_M,
                     math.radians(lon_deg - home[1]) * EARTH_RADIUS_M * math.cos(lat0), -height_m])


def waypoint_times(name: str, spacing_m: float) -> np.ndarray:
    """Times (s) of the reference at which the path has advanced about spacing_m since the last."""
    ref = REFERENCES[name]
    t = np.linspace(0.0, ref.duration_s, 2001)
    p = ref.derivatives(t)[0]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    n = max(1, round(arc[-1] / spacing_m))
    return np.interp(np.linspace(0.0, arc[-1], n + 1), arc, t)


def mission_items(name: str, home, spacing_m: float = 0.25) -> list[Item]:
    """Take-off, the path of scenario `name` (line or circle), land; global frame relative to home."""
    ref, times = REFERENCES[name], waypoint_times(name, spacing_m)
    p = ref.derivatives(times)[0]
    rel, no_position = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_MISSION
    reached_m = spacing_m / 2

    def at(enu_m):
        return ned_to_latlon(home, frames.enu_to_ned(enu_m))

    items = [Item(mavlink.MAV_CMD_NAV_TAKEOFF, rel, (0, 0, 0, math.nan), *at((0.0, 0.0, p[0][2])))]
    items.append(Item(mavlink.MAV_CMD_NAV_WAYPOINT, rel, (START_HOLD_S, reached_m, 0, math.nan), *at(p[0])))
    for k in range(1, len(times)):
        speed = max(MIN_SPEED_MPS, float(np.linalg.norm(p[k] - p[k - 1]) / (times[k] - times[k - 1])))
        items.append(Item(mavlink.MAV_CMD_DO_CHANGE_SPEED, no_position, (1, speed, -1, 0)))
        items.append(Item(mavlink.MAV_CMD_NAV_WAYPOINT, rel, (0, reached_m, 0, math.nan), *at(p[k])))
    items.append(Item(mavlink.MAV_CMD_NAV_LAND, rel, (0, 0, 0, math.nan), *at((*p[-1][:2], 0.0))))
    return items


def path_polyline_enu(name: str, n: int = 2001) -> np.ndarray:
    """The path of scenario `name` as a dense polyline, (n, 3) ENU m."""
    ref = REFERENCES[name]
    return ref.derivatives(np.linspace(0.0, ref.duration_s, n))[0]


def setpoint(name: str, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (m), velocity (m/s), acceleration (m/s^2) of p_ref(t), NED, for the setpoint stream;
    before t = 0 the start point at rest (the hold), after the end the end point at rest."""
    ref = REFERENCES[name]
    d = ref.derivatives(min(max(t_s, 0.0), ref.duration_s))[:3, 0]
    if not 0.0 <= t_s <= ref.duration_s:
        d[1:] = 0.0
    return tuple(np.asarray(frames.enu_to_ned(v)) for v in d)
