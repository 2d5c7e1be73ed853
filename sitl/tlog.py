"""The SITL's --tlog file: every frame it sends and receives, in the tlog format of wire.tlog
(MAVProxy's), stamped with the wall-clock time."""
from __future__ import annotations

import time

from wire.tlog import record


class Tlog:
    def __init__(self, path: str):
        """Opens (truncates) the file now; OSError if it cannot be written."""
        self._f = open(path, "wb")

    def write(self, frame: bytes) -> None:
        self._f.write(record(frame, time.time()))

    def close(self) -> None:
        self._f.close()
