"""Limits per source: token buckets keyed by the client's address, so that one source's flood (wrong keys,
guessed class codes) costs that source alone and never refuses or delays anyone else.

``SOURCE`` is the address of the request being handled (the guard sets it for every request; a thread started
with ``asyncio.to_thread`` sees it too), so the domain can ask without each route passing it down.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from contextvars import ContextVar

from ..clock import REAL, Clock

SOURCE: ContextVar[str] = ContextVar("gantry_source", default="")


class TooManyError(Exception):
    """This source has tried too often lately (HTTP 429, with Retry-After)."""

    def __init__(self, message: str, retry_after_s: float) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class Buckets:
    """A token bucket per key: ``burst`` at once, refilled at ``rate_per_s``; the ``max_keys`` most recent kept
    (a forgotten key starts full again, which an attacker with that many addresses could have had anyway)."""

    def __init__(self, rate_per_s: float, burst: float, clock: Clock = REAL, max_keys: int = 4096) -> None:
        self.rate, self.burst, self.clock, self.max_keys = rate_per_s, burst, clock, max_keys
        self._b: OrderedDict[str, tuple[float, float]] = OrderedDict()  # key -> (tokens, at)
        self._lock = threading.Lock()

    def _level(self, key: str, now: float) -> float:
        tokens, at = self._b.get(key, (self.burst, now))
        return min(self.burst, tokens + (now - at) * self.rate)

    def full(self, key: str) -> bool:
        """Whether the key has not used any of its burst lately."""
        with self._lock:
            return self._level(key, self.clock.now()) >= self.burst

    def wait_s(self, key: str) -> float:
        """0 if the key has a token now (none spent), else the seconds until it has."""
        with self._lock:
            tokens = self._level(key, self.clock.now())
        return 0.0 if tokens >= 1 else (1 - tokens) / self.rate

    def take(self, key: str) -> float:
        """0 if the key may go now (a token spent), else the seconds until it may."""
        now = self.clock.now()
        with self._lock:
            tokens = self._level(key, now)
            if tokens < 1:
                self._b[key] = (tokens, now)
                self._b.move_to_end(key)
                return (1 - tokens) / self.rate
            self._b[key] = (tokens - 1, now)
            self._b.move_to_end(key)
            while len(self._b) > self.max_keys:
                self._b.popitem(last=False)
            return 0.0
