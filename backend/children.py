"""Child processes (rig processes, design workers): how they start, and they never see the terminal's Ctrl+C.

Ctrl+C in a terminal signals the whole foreground process group: a child
still importing would print a KeyboardInterrupt traceback, and a rig process
must stop only when its server tells it to (motors off first). A signal that
is ignored when a child is started stays ignored in it (across exec, which
the spawn method uses), so children are started with SIGINT ignored.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from multiprocessing.context import ForkServerContext, SpawnContext
from typing import Literal, get_args

# The two ways a child starts (Settings.start_method, GANTRY_START_METHOD):
# - "spawn" (the default): a fresh interpreter each, that imports numpy, numba, python-control and the twin and
#   loads the kernels itself: 1-3 s of CPU a child, 5-6 s of a server's start on two cores;
# - "forkserver": one parent per server has imported and warmed all of that once (backend.preload), and each
#   child is a fork of it, ready in about 10 ms. The first child waits for that parent's own warm-up (about 5 s
#   from numba's cache), which blocks the thread starting it; a child sees the environment as it was when the
#   parent started, so a board's rig process (its SDK's library path, the board double's settings) is always
#   spawned, whatever the setting (backend.rig.link).
StartMethod = Literal["spawn", "forkserver"]
START_METHODS: tuple[str, ...] = get_args(StartMethod)
PRELOAD = ["backend.preload"]


def context(method: str) -> SpawnContext | ForkServerContext:
    """The multiprocessing context children start with (``method``: one of START_METHODS)."""
    if method not in START_METHODS:
        raise ValueError(f"start method {method!r}: expected one of {', '.join(START_METHODS)}")
    if method == "spawn":
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


@contextmanager
def without_ctrl_c() -> Iterator[None]:
    """Children started inside ignore SIGINT (from the main thread only: elsewhere there is no terminal to fear)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
