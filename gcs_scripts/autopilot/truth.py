"""The vehicle's true state from our SITL, beside the flight, and the tracking errors against it.

The SITL's ground-station link (`python -m sitl`'s UDP port, docs/sitl.md section 7) streams
LOCAL_POSITION_NED of the true state, time_boot_ms in sim time; `Truth` asks it at `rate_hz` (of
wall time: the SITL paces that stream so) and records it in a thread, ENU (vehicle.frames), with
the wall time each sample came.

Errors: cross-track, the distance of each flown position to the path's polyline; time-parametrised,
|p_ref(t) - p(t)| with gcs_scripts.metrics. RMS / max / final as metrics.tracking_metrics.
"""
from __future__ import annotations

import threading
import time

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from vehicle import frames

from .. import metrics
from .link import connection_string


class Truth:
    """Records the SITL's LOCAL_POSITION_NED at `address` until closed; samples() as arrays."""

    def __init__(self, address: str, rate_hz: float = 200.0):
        self.conn = mavutil.mavlink_connection(connection_string(address), source_system=246, dialect="common")
        self.rate_hz, self.address = rate_hz, address
        self._rows: list[tuple[float, float, float, float, float]] = []  # wall s, sim s, e, n, u
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._hello()
        if self.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5.0) is None:
            raise TimeoutError(f"no LOCAL_POSITION_NED from the SITL at {self.address} within 5 s (--truth)")
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()

    def _hello(self) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.conn.mav.command_long_send(0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / self.rate_hz, 0, 0, 0, 0, 0)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            if time.monotonic() - last > 2.0:  # stay a known peer (the SITL forgets one after 10 s)
                self._hello()
                last = time.monotonic()
            m = self.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
            if m is not None:
                self._rows.append((time.monotonic(), m.time_boot_ms * 1e-3, *frames.ned_to_enu((m.x, m.y, m.z))))

    def samples(self, since_wall_s: float = -np.inf, until_wall_s: float = np.inf):
        """(wall s, sim s, positions ENU m (K, 3)) received between the two wall times."""
        rows = np.array([r for r in list(self._rows) if since_wall_s <= r[0] <= until_wall_s]).reshape(-1, 5)
        return rows[:, 0], rows[:, 1], rows[:, 2:]

    def latest_sim_s(self) -> float:
        return self._rows[-1][1]


def cross_track_m(pos_enu_m, polyline_enu_m) -> np.ndarray:
    """Distance (m) of each position (K, 3) to the polyline (N, 3): to its nearest segment."""
    p = np.asarray(pos_enu_m)[:, None, :]
    a, b = np.asarray(polyline_enu_m)[:-1], np.asarray(polyline_enu_m)[1:]
    ab = b - a
    u = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + u[..., None] * ab), axis=-1).min(axis=1)


def summary(errors_m) -> dict[str, float]:
    """{"rms_m", "max_m", "final_m"} of an error series, as metrics.tracking_metrics gives them."""
    e = np.asarray(errors_m, dtype=float)
    return metrics.tracking_metrics(np.column_stack([e, np.zeros((len(e), 2))]), np.zeros((len(e), 3)))
