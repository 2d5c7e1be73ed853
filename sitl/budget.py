"""A token bucket: what a peer may cost the SITL (bytes answered, messages streamed, tlog bytes)."""
from __future__ import annotations


class TokenBucket:
    """At most `rate` units per second of wall time on average and `burst` units at once."""

    def __init__(self, rate: float, burst: float, now_s: float):
        self.rate = rate
        self.burst = burst
        self._tokens = burst
        self._t_s = now_s

    def take(self, n: float, now_s: float) -> bool:
        """True (and n units spent) if n units are left at wall time now_s (s), else False."""
        if now_s > self._t_s:
            self._tokens = min(self.burst, self._tokens + (now_s - self._t_s) * self.rate)
            self._t_s = now_s
        if n > self._tokens:
            return False
        self._tokens -= n
        return True
