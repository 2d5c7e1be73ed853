"""The telemetry log (.tlog) format, as MAVProxy writes it: for each MAVLink frame, the wall-clock
time in microseconds since the Unix epoch as a big-endian uint64, then the frame's bytes.
pymavlink (`mavutil.mavlink_connection(path)`) and MAVProxy read it back.

Only the format lives here (no file is opened): the SITL's --tlog (sitl.tlog) and the recording
client of gcs_scripts.identify write `record(...)`s to their files.
"""
from __future__ import annotations

import struct

TIMESTAMP = struct.Struct(">Q")
"""A record's header: Unix time in us, big-endian uint64."""


def record(frame: bytes, unix_time_s: float) -> bytes:
    """One tlog record: the frame stamped with the wall-clock time `unix_time_s` (s since the epoch)."""
    return TIMESTAMP.pack(int(unix_time_s * 1e6)) + frame
