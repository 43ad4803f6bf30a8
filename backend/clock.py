"""Time as a parameter: the lab's domain asks a ``Clock`` for the time and for its sleeps, never ``time`` itself.

Production passes ``REAL`` (the machine's monotonic and wall clocks, asyncio's sleep); a test passes a
``VirtualClock`` and a 20-minute slot passes in a millisecond. A field that holds a time says which clock in
its name: ``*_mono_s`` is ``clock.now()``'s, ``*_wall_s`` is ``clock.wall()``'s (replicas share only the wall).
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import time
from typing import Protocol

__all__ = ["REAL", "Clock", "JumpClock", "RealClock", "VirtualClock"]


class Clock(Protocol):
    def now(self) -> float:
        """Monotonic seconds (only differences mean anything)."""

    def wall(self) -> float:
        """Seconds since the Unix epoch, UTC."""

    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of this clock's time."""


class RealClock:
    """The machine's clocks."""

    def now(self) -> float:
        return time.monotonic()

    def wall(self) -> float:
        return time.time()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(seconds)


REAL: Clock = RealClock()


class JumpClock(RealClock):
    """The machine's clocks, moved on at once by ``jump``: for an end-to-end test whose sockets, rig processes
    and hand-overs run on the wall while the lab's own deadlines (a 10-minute slot, a call, a grace) are jumped
    over, instead of waited for. Its sleeps are real ones (its loop serves real I/O); both clocks move together.
    A jump is one float's assignment, so any thread may make it (a test beside the server's loop)."""

    def __init__(self) -> None:
        self.offset_s = 0.0

    def now(self) -> float:
        return time.monotonic() + self.offset_s

    def wall(self) -> float:
        return time.time() + self.offset_s

    def jump(self, seconds: float) -> None:
        """Move both clocks ``seconds`` on (never back: a monotonic clock does not go back)."""
        if not seconds >= 0:
            raise ValueError(f"a jump of {seconds} s: a clock only moves on")
        self.offset_s += seconds


class VirtualClock:
    """A clock that moves only when told (``advance``), or, with ``autojump``, by itself to the next sleeper's
    deadline whenever every task of the loop waits (trio's ``MockClock(autojump_threshold=0)``).

    ``wall`` is ``now`` plus a fixed epoch, so both clocks move together. Sleepers wake in deadline order, and
    each wakes only once the loop has run everything that was ready before it (so a virtual hour of half-second
    ticks runs every tick, in order)."""

    def __init__(self, start_wall_s: float = 1_800_000_000.0, autojump: bool = False) -> None:
        self._t = 0.0
        self._epoch = start_wall_s
        self._seq = itertools.count()
        self._sleepers: list[tuple[float, int, asyncio.Future[None]]] = []
        self.autojump = autojump
        self._jumper: asyncio.Task[None] | None = None

    def now(self) -> float:
        return self._t

    def wall(self) -> float:
        return self._epoch + self._t

    async def sleep(self, seconds: float) -> None:
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (self._t + max(0.0, seconds), next(self._seq), fut))
        if self.autojump and (self._jumper is None or self._jumper.done()):
            self._jumper = asyncio.create_task(self._jump())
        try:
            await fut
        finally:
            if not fut.done():
                fut.cancel()

    async def advance(self, seconds: float) -> None:
        """Move ``seconds`` on, waking every sleeper on the way in deadline order (each given a turn of the
        loop to act before the next deadline is reached)."""
        end = self._t + seconds
        while True:
            self._drop_cancelled()
            if not self._sleepers or self._sleepers[0][0] > end:
                break
            await self._wake_next()
        self._t = max(self._t, end)
        await _settle()

    async def _wake_next(self) -> None:
        deadline, _, fut = heapq.heappop(self._sleepers)
        self._t = max(self._t, deadline)
        if not fut.done():
            fut.set_result(None)
        await _settle()

    def _drop_cancelled(self) -> None:
        while self._sleepers and self._sleepers[0][2].done():
            heapq.heappop(self._sleepers)

    async def _jump(self) -> None:
        while True:
            await _settle()
            self._drop_cancelled()
            if not self._sleepers:
                return
            await self._wake_next()


async def _settle(rounds: int = 20) -> None:
    """Let the loop run what is ready (a few passes: a woken task may wake another)."""
    for _ in range(rounds):
        await asyncio.sleep(0)
