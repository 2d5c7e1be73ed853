"""A telemetry log (.tlog) as MAVProxy writes it: for each MAVLink frame, the wall-clock time in
microseconds since the Unix epoch as a big-endian uint64, then the frame's bytes. pymavlink
(`mavutil.mavlink_connection(path)`) and MAVProxy read it back."""
from __future__ import annotations

import struct
import time


class Tlog:
    def __init__(self, path: str):
        """Opens (truncates) the file now; OSError if it cannot be written."""
        self._f = open(path, "wb")

    def write(self, frame: bytes) -> None:
        self._f.write(struct.pack(">Q", int(time.time() * 1e6)) + frame)

    def close(self) -> None:
        self._f.close()
