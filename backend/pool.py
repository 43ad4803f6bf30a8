"""Heavy design work (twin predictions, batches) in a pool of worker processes, with a bounded queue.

Outside the event loop and outside every rig process: a flood of design
requests costs these workers, not the server's responsiveness nor any loop.
The workers run at a lower priority where the OS allows it. When the pool and
its queue are full the answer is 503 with Retry-After at once, instead of
queueing for tens of seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing as mp
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from fastapi import HTTPException

from gantry_core import GantryError

log = logging.getLogger("gantry.pool")
T = TypeVar("T")


def _init() -> None:
    if hasattr(os, "nice"):  # POSIX: design work yields the CPU to the rig processes
        with contextlib.suppress(OSError):
            os.nice(10)
    from gantry_core.twin import Regulator, Scenario, simulate  # load the compiled kernels once per worker

    simulate(Regulator((1.0, 0.0, 0.0, 0.0)), Scenario(0.01))


def _call(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[str, Any]:
    """In the worker: the result, or the HTTP error it raised (exceptions cross the process boundary as data)."""
    try:
        return "ok", fn(*args)
    except HTTPException as exc:
        return "http", (exc.status_code, exc.detail)
    except GantryError as exc:
        return "http", (422, [{"loc": ["body"], "msg": str(exc), "type": "value_error"}])


class DesignPool:
    def __init__(self, workers: int, queue: int) -> None:
        self.workers, self.capacity = workers, workers + queue
        self._pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init)
        self.inflight = 0
        self.refused = 0

    def warm(self) -> None:
        """Start the workers now (each loads the kernels), not at the first request."""
        for _ in range(self.workers):
            self._pool.submit(int)

    @property
    def full(self) -> bool:
        return self.inflight >= self.capacity

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        if self.full:
            self.refused += 1
            raise HTTPException(503, detail=f"the design workers are busy ({self.inflight} requests in hand): "
                                            "try again in a second", headers={"Retry-After": "1"})
        self.inflight += 1
        try:
            kind, value = await asyncio.get_running_loop().run_in_executor(self._pool, _call, fn, args)
        finally:
            self.inflight -= 1
        if kind == "http":
            status, detail = value
            raise HTTPException(status, detail=detail)
        return value

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
