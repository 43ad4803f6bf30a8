"""From the rig's loops to its channel: control messages never dropped, samples through a bounded buffer.

The loop only appends to an in-memory buffer and returns; one sender thread
writes to the channel. When the channel backs up (the server is slow or
stalled), the oldest sample chunks are not queued and the loop is told so, so
it can mark a gap; the loop itself never waits.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import Any

log = logging.getLogger("gantry.rig.outbox")


class Outbox:
    def __init__(self, channel: Any, max_chunks: int = 500) -> None:
        self._channel = channel
        self._control: deque[dict[str, Any]] = deque()
        self._rows: deque[dict[str, Any]] = deque()
        self._max = max_chunks
        self._cv = threading.Condition()
        self._closed = False
        self.broken = False
        self._thread = threading.Thread(target=self._send, name="gantry-rig-sender", daemon=True)
        self._thread.start()

    def control(self, msg: dict[str, Any]) -> None:
        """A reply, state change or event: always sent, in order."""
        with self._cv:
            self._control.append(msg)
            self._cv.notify()

    def rows(self, msg: dict[str, Any]) -> bool:
        """A chunk of samples; False (not queued) when the buffer is full."""
        with self._cv:
            if len(self._rows) >= self._max:
                return False
            self._rows.append(msg)
            self._cv.notify()
            return True

    def _send(self) -> None:
        while True:
            with self._cv:
                while not (self._control or self._rows or self._closed):
                    self._cv.wait()
                if self._control:
                    msg = self._control.popleft()
                elif self._rows:
                    msg = self._rows.popleft()
                else:
                    return
            try:
                self._channel.send(msg)
            except (OSError, EOFError, ValueError):
                self.broken = True  # the server is gone: the loops see it through the server watch
                return

    def close(self, timeout_s: float = 2.0) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(timeout_s)
