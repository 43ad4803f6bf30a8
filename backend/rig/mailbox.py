"""From the rig process's worker threads to the loop thread: a command runs between two samples, or, if the
loop has not taken it by its deadline, never (the answer the server gives is the truth)."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from .errors import state_error

__all__ = ["Mailbox"]


class Mailbox:
    def __init__(self) -> None:
        self._q: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()

    def empty(self) -> bool:
        return self._q.empty()

    def run_pending(self) -> None:
        """In the loop thread, between two samples: everything that was sent, in order."""
        while not self._q.empty():
            self._q.get_nowait()()

    def send(self, fn: Callable[[], None], deadline: float, after: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        """Run fn in the loop thread; cancelled (never run later) if not taken by ``deadline`` (time.monotonic).
        Returns what ``after`` says just after fn, in the loop thread (the sample it took effect at)."""
        done = threading.Event()
        gate = threading.Lock()
        status = {"taken": False, "cancelled": False}
        error: list[BaseException] = []
        got: dict[str, Any] = {}

        def wrapped() -> None:
            with gate:
                if status["cancelled"]:
                    return
                status["taken"] = True
            try:
                fn()
                got.update(after())
            except BaseException as exc:  # handed back to the caller's thread
                error.append(exc)
            finally:
                done.set()

        self._q.put(wrapped)
        if not done.wait(max(0.0, deadline - time.monotonic())):
            with gate:
                if not status["taken"]:
                    status["cancelled"] = True
                    raise state_error("the control loop did not take the command in time: it was not run")
            done.wait()
        if error:
            raise error[0]
        return got
