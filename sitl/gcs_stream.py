"""The ground-station stream of one peer: which messages it gets and how often, in wall time.

Intervals are set by MAV_CMD_SET_MESSAGE_INTERVAL (us; -1 off, 0 back to the default) or by the
older REQUEST_DATA_STREAM; the defaults below let a ground station that asks for nothing still see
a live vehicle.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

STREAMABLE = (
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
    mavlink2.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS,
)
DEFAULT_INTERVAL_S = {
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.2,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.2,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}
"""BATTERY_STATUS is due every second but sent only while the vehicle has a battery (sitl.core)."""
MIN_INTERVAL_S = 0.01
"""The shortest interval of a stream message (100 Hz); shorter requests get this."""


class GcsStream:
    def __init__(self, now_s: float):
        self.interval_s: dict[int, float] = dict(DEFAULT_INTERVAL_S)
        self._due_s: dict[int, float] = {m: now_s for m in self.interval_s}

    def set_interval_us(self, msgid: int, interval_us: float, now_s: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics; False for a message we do not stream or an
        interval that is not a finite number."""
        if msgid not in STREAMABLE or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            self.interval_s.pop(msgid, None)
            self._due_s.pop(msgid, None)
            return True
        if interval_us == 0:
            if msgid not in DEFAULT_INTERVAL_S:
                self.interval_s.pop(msgid, None)
                self._due_s.pop(msgid, None)
                return True
            interval_s = DEFAULT_INTERVAL_S[msgid]
        else:
            interval_s = max(MIN_INTERVAL_S, interval_us * 1e-6)
        self.interval_s[msgid] = interval_s
        self._due_s[msgid] = now_s
        return True

    def set_all_rate_hz(self, rate_hz: float, now_s: float) -> None:
        """REQUEST_DATA_STREAM for all streams: every default message at rate_hz; 0 stops all."""
        for msgid in DEFAULT_INTERVAL_S:
            self.set_interval_us(msgid, 1e6 / rate_hz if rate_hz > 0 else -1, now_s)

    def due(self, now_s: float) -> list[int]:
        """Message ids due now; each is scheduled again one interval later (no catch-up bursts)."""
        out = []
        for msgid, t in self._due_s.items():
            if t <= now_s:
                out.append(msgid)
                nxt = t + self.interval_s[msgid]
                self._due_s[msgid] = nxt if nxt > now_s else now_s + self.interval_s[msgid]
        return out

    def next_due_s(self) -> float | None:
        return min(self._due_s.values(), default=None)
