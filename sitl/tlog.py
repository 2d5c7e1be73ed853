"""The SITL's --tlog file: every frame it sends and receives, in the tlog format of wire.tlog
(MAVProxy's), stamped with the wall-clock time.

A write that fails (a full disk) is logged once and ends the logging; the vehicle flies on, and
close() does not raise. Frames from peers that do not drive the vehicle ("foreign") are recorded up
to FOREIGN_BYTES_PER_S a second; the rest is counted in `skipped`."""
from __future__ import annotations

import logging
import time

from wire.tlog import record

from .budget import TokenBucket

log = logging.getLogger("sitl")

FOREIGN_BYTES_PER_S = 65536
"""Bytes of foreign frames recorded per second of wall time at most (and at once)."""


class Tlog:
    def __init__(self, path: str, clock=time.monotonic):
        """Opens (truncates) the file now; OSError if it cannot be written."""
        self.path = path
        self._f = open(path, "wb")
        self._clock = clock
        self._foreign = TokenBucket(FOREIGN_BYTES_PER_S, FOREIGN_BYTES_PER_S, clock())
        self.skipped = 0
        """Foreign frames not recorded (over FOREIGN_BYTES_PER_S)."""
        self.failed = False
        """True once a write failed: nothing more is recorded."""

    def write(self, frame: bytes, foreign: bool = False) -> None:
        if self.failed:
            return
        if foreign and not self._foreign.take(len(frame), self._clock()):
            self.skipped += 1
            return
        try:
            self._f.write(record(frame, time.time()))
        except OSError as e:
            self._fail(e)

    def _fail(self, e: OSError) -> None:
        self.failed = True
        log.error("--tlog %s: %s; logging stopped, the vehicle flies on", self.path, e.strerror or e)

    def close(self) -> None:
        try:
            self._f.close()
        except OSError as e:
            if not self.failed:
                self._fail(e)
