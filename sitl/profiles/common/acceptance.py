"""The acceptance flight's figures and verdict, alike for every autopilot's flight check: climb to
the takeoff altitude without passing it by more than 0.3 m, altitude within 0.3 m and position
within 0.5 m of the takeoff point for 20 s, heading kept within 10 deg. Times are sim time."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

TAKEOFF_ALT_M = 2.5
OVERSHOOT_M = 0.3
ALT_TOL_M = 0.3
POS_TOL_M = 0.5
HEADING_TOL_DEG = 10.0
HOLD_S = 20.0
SETTLE_S = 3.0
"""Hold window start: this long after the autopilot's estimate first comes within 0.1 m of the takeoff altitude."""


@dataclass
class Track:
    """Samples of one source: sim time s, NED position m, yaw rad."""

    t_s: list = field(default_factory=list)
    pos_ned_m: list = field(default_factory=list)
    yaw_t_s: list = field(default_factory=list)
    yaw_rad: list = field(default_factory=list)

    def add(self, msg) -> None:
        if msg.get_type() == "LOCAL_POSITION_NED":
            self.t_s.append(msg.time_boot_ms / 1e3)
            self.pos_ned_m.append((msg.x, msg.y, msg.z))
        elif msg.get_type() == "ATTITUDE":
            self.yaw_t_s.append(msg.time_boot_ms / 1e3)
            self.yaw_rad.append(msg.yaw)

    def between(self, t0_s: float, t1_s: float) -> list:
        return [p for t, p in zip(self.t_s, self.pos_ned_m) if t0_s <= t <= t1_s]

    def at(self, t_s: float):
        """The last position at or before t_s."""
        return [p for t, p in zip(self.t_s, self.pos_ned_m) if t <= t_s][-1]

    def yaw_between(self, t0_s: float, t1_s: float) -> list:
        return [y for t, y in zip(self.yaw_t_s, self.yaw_rad) if t0_s <= t <= t1_s]


def judge(track: Track, takeoff_s: float, hold_start_s: float, land_s: float) -> dict[str, float]:
    """The flight's figures from one source: max altitude, altitude and position errors in the hold
    window, the largest heading change from takeoff to landing."""
    x0, y0, _ = track.at(takeoff_s)
    flight = track.between(takeoff_s, land_s)
    hold = track.between(hold_start_s, hold_start_s + HOLD_S)
    yaw0 = track.yaw_between(0.0, takeoff_s)[-1]
    yaws = track.yaw_between(takeoff_s, land_s)
    return {
        "max_alt_m": max(-z for _, _, z in flight),
        "hold_alt_err_m": max(abs(-z - TAKEOFF_ALT_M) for _, _, z in hold),
        "hold_pos_err_m": max(math.hypot(x - x0, y - y0) for x, y, _ in hold),
        "heading_change_deg": max(abs(math.degrees(math.remainder(y - yaw0, 2 * math.pi))) for y in yaws),
        "hold_samples": len(hold),
    }


def passed(figures: dict[str, float]) -> bool:
    return (figures["max_alt_m"] <= TAKEOFF_ALT_M + OVERSHOOT_M and figures["hold_alt_err_m"] <= ALT_TOL_M
            and figures["hold_pos_err_m"] <= POS_TOL_M and figures["heading_change_deg"] <= HEADING_TOL_DEG
            and figures["hold_samples"] > 0)


class Flight:
    """Both processes of a flight check and their MAVLink links; a subclass reads them in pump."""

    def pump(self, wall_s: float) -> None:
        """Read every link for wall_s seconds of wall time, keeping what the check needs."""
        raise NotImplementedError

    def wait(self, condition, timeout_wall_s: float) -> bool:
        """Pump until condition() holds (True) or timeout_wall_s of wall time has passed (False)."""
        end = time.monotonic() + timeout_wall_s
        while time.monotonic() < end:
            self.pump(0.1)
            if condition():
                return True
        return False
