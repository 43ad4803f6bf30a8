"""Child processes (rig processes, design workers) never see the terminal's Ctrl+C.

Ctrl+C in a terminal signals the whole foreground process group: a child
still importing would print a KeyboardInterrupt traceback, and a rig process
must stop only when its server tells it to (motors off first). A signal that
is ignored when a child is started stays ignored in it (across exec, which
the spawn method uses), so children are started with SIGINT ignored.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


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
