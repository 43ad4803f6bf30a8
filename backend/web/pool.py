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
import importlib
import logging
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from fastapi import HTTPException

from gantry_core import GantryError

from ..children import context, without_ctrl_c
from ..errors import LabError
from .errors import status_of

log = logging.getLogger("gantry.pool")
T = TypeVar("T")


def _init() -> None:
    if hasattr(os, "nice"):  # POSIX: design work yields the CPU to the rig processes
        with contextlib.suppress(OSError):
            os.nice(10)
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    warm_up()


def _exit_with_parent(parent: int) -> None:
    """A worker whose server was killed (SIGKILL) would wait forever on its queue: it goes when its parent does."""
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(0)


def warm_up() -> None:
    """What the first design requests would otherwise pay for (5-6 s): python-control's import, and numba's
    kernels compiled (or loaded from the cache in NUMBA_CACHE_DIR) for one run and for a batch."""
    from gantry_core import LinearModel, place_gains
    from gantry_core.twin import IntegralTracker, Regulator, Scenario, simulate, simulate_batch

    model = LinearModel.from_params()
    place_gains(model, ["-1.8+1.9j", "-1.8-1.9j", -10, -20])
    place_gains(model, ["-2+2j", "-2-2j", "-7+3j", "-7-3j", -10], controller="integral")
    simulate(Regulator((1.0, 0.0, 0.0, 0.0)), Scenario(0.01), output_rate_hz=100.0)
    simulate_batch([Regulator((1.0, 0.0, 0.0, 0.0)), IntegralTracker((1.0, 0.0, 0.0, 0.0, -1.0))], Scenario(0.01))
    # and the modules whose functions the jobs name: a job unpickles its function by importing its module,
    # which the first request after "warm" would otherwise pay (~0.3 s, seconds on a busy machine)
    for name in ("design", "explore", "shaping", "simulate", "calibrate"):
        importlib.import_module(f"{__package__}.routers.{name}")


def _call(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[str, Any]:
    """In the worker: the result, or the HTTP error it raised (exceptions cross the process boundary as data)."""
    try:
        return "ok", fn(*args)
    except HTTPException as exc:
        return "http", (exc.status_code, exc.detail)
    except LabError as exc:
        return "http", (status_of(exc), exc.detail)
    except GantryError as exc:
        return "http", (422, [{"loc": ["body"], "msg": str(exc), "type": "value_error"}])


class DesignPool:
    def __init__(self, workers: int, queue: int, start_method: str = "spawn") -> None:
        """``start_method``: how the workers start (``children.START_METHODS``)."""
        self.workers, self.capacity = workers, workers + queue
        self._start_method = start_method
        self._pool = self._new_pool()
        self.inflight = 0
        self.refused = 0
        self._warming: list[Any] = []
        self._stopping: asyncio.Future[None] | None = None  # set when the server is asked to stop

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(self.workers, mp_context=context(self._start_method), initializer=_init)

    def _renew(self, broken: ProcessPoolExecutor) -> None:
        """A worker died (killed, out of memory, its forkserver gone): the executor is broken for good, and every
        later request would fail with it. A new pool takes its place, warming up; the broken one is let go."""
        if self._pool is not broken:  # renewed already, by a request that met the same death
            return
        log.error("a design worker died: its pool is replaced by a new one, warming up")
        self._pool = self._new_pool()
        self.warm()
        threading.Thread(target=_stop, args=(broken,), name="gantry-pool-stop", daemon=True).start()  # not in the loop

    def warm(self) -> None:
        """Start the workers now, in the background: each warms up (:func:`warm_up`) before its first job."""
        with without_ctrl_c():  # the workers are started now, by these submissions
            self._warming = [self._pool.submit(int) for _ in range(self.workers)]

    @property
    def warmed(self) -> int:
        """How many workers have warmed up."""
        return sum(f.done() for f in self._warming)

    @property
    def ready(self) -> bool:
        """Every worker has warmed up: the first design request is as fast as any other."""
        return bool(self._warming) and self.warmed == len(self._warming)

    @property
    def full(self) -> bool:
        return self.inflight >= self.capacity

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        if self.full:
            self.refused += 1
            raise HTTPException(503, detail=f"the design workers are busy ({self.inflight} requests in hand): "
                                            "try again in a second", headers={"Retry-After": "1"})
        self.inflight += 1
        loop = asyncio.get_running_loop()
        if self._stopping is None:
            self._stopping = loop.create_future()
        pool = self._pool
        try:
            job = loop.run_in_executor(pool, _call, fn, args)
            await asyncio.wait((job, self._stopping), return_when=asyncio.FIRST_COMPLETED)
            if not job.done():  # a worker still warming up would hold the server's exit up for seconds
                job.cancel()
                raise HTTPException(503, detail="the server is stopping")
            kind, value = job.result()
        except BrokenProcessPool:  # never a 500: the request is refused as a busy one, and the pool renewed
            self._renew(pool)
            raise HTTPException(503, detail="a design worker stopped while this request waited for it; new workers "
                                            "are starting: try again in a few seconds",
                                headers={"Retry-After": "5"}) from None
        finally:
            self.inflight -= 1
        if kind == "http":
            status, detail = value
            raise HTTPException(status, detail=detail)
        return value

    def stopping(self) -> None:
        """The server was asked to stop: every request waiting for a worker is answered 503 now."""
        if self._stopping is None:
            self._stopping = asyncio.get_running_loop().create_future()
        if not self._stopping.done():
            self._stopping.set_result(None)

    def close(self) -> None:
        """Stop the workers now: they hold nothing worth waiting for, and one still warming up (tens of seconds
        at its low priority on a busy machine) would hold up the server's exit."""
        _stop(self._pool)


def _stop(pool: ProcessPoolExecutor) -> None:
    # the executor has no public way to stop its workers, and forgets them in shutdown(): taken first (else the
    # interpreter's exit joins its thread, which waits for every worker to finish warming up)
    procs = list((pool._processes or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(OSError):
            proc.terminate()
    for proc in procs:
        proc.join(5)
