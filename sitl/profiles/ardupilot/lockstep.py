"""ArduPilot's lock-step rule, as a pure state machine (no sockets, no physics).

ArduPilot sends one servo packet per physics step and blocks until it gets an answer; frame_count
goes up by one per answered step, and a packet it got no answer to is re-sent (same frame_count)
about once a second. So, from one source (host, port):
- frame_count + 1: STEP once; more than + 1 (ArduPilot lost track): JUMP, stepped once and logged;
- the same frame_count: REPEAT the last answer, no step;
- the first packet: START; a new source after `silence_s` without an accepted packet from the
  current one, or frame_count back to 0 after `silence_s` (ArduPilot restarted): RESTART; both
  reset the vehicle, then step once;
- a new source while the current one is alive (an accepted packet within `silence_s`): REFUSED,
  ignored (a stray sender cannot take over or reset a flight);
- any other frame_count from behind: STALE, ignored (a late duplicate). Time never moves on it.
frame_count is uint32 and wraps: differences are taken modulo 2^32.
"""
from __future__ import annotations

from enum import Enum
from typing import NamedTuple

RESTART_SILENCE_S = 1.0
_WRAP = 1 << 32


class Verdict(Enum):
    START = "start"
    STEP = "step"
    JUMP = "jump"
    REPEAT = "repeat"
    RESTART = "restart"
    STALE = "stale"
    REFUSED = "refused"


class Decision(NamedTuple):
    verdict: Verdict
    skipped: int = 0
    """JUMP: frame counts skipped."""
    reason: str = ""
    """RESTART: why (for the log)."""


class FrameRule:
    def __init__(self, silence_s: float = RESTART_SILENCE_S):
        self.silence_s = silence_s
        self.source = None
        self.frame_count: int | None = None
        self._accepted_s = 0.0

    def judge(self, source, frame_count: int, now_s: float) -> Decision:
        """The verdict on one packet from `source` at wall-clock `now_s` (s)."""
        if self.source is None:
            decision = Decision(Verdict.START)
        elif source != self.source:
            if now_s - self._accepted_s < self.silence_s:
                return Decision(Verdict.REFUSED)
            decision = Decision(Verdict.RESTART, reason=f"new source {source}")
        else:
            delta = (frame_count - self.frame_count) % _WRAP
            if delta == 0:
                decision = Decision(Verdict.REPEAT)
            elif delta == 1:
                decision = Decision(Verdict.STEP)
            elif delta < _WRAP // 2:
                decision = Decision(Verdict.JUMP, skipped=delta - 1)
            elif frame_count == 0 and now_s - self._accepted_s >= self.silence_s:
                decision = Decision(Verdict.RESTART, reason=f"frame_count 0 after {now_s - self._accepted_s:.1f} s")
            else:
                return Decision(Verdict.STALE)
        self.source, self.frame_count, self._accepted_s = source, frame_count, now_s
        return decision
