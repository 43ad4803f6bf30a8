"""Fan-out from the control loop to websocket clients: one bounded queue per client.

The loop thread never awaits a client. It hands each message to the event loop
(``call_soon_threadsafe``); a client whose queue is full loses its oldest frame
and is told how many it lost.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from typing import Any

log = logging.getLogger("gantry.hub")


class Subscriber:
    def __init__(self, maxsize: int) -> None:
        self.queue: asyncio.Queue[str] = asyncio.Queue(maxsize)  # JSON text, serialised once for everyone
        self.dropped = 0


class Hub:
    """Publishes to every subscriber of one session."""

    def __init__(self, loop: asyncio.AbstractEventLoop, maxsize: int = 64) -> None:
        self._loop = loop
        self._maxsize = maxsize
        self._subs: set[Subscriber] = set()

    def subscribe(self) -> Subscriber:
        sub = Subscriber(self._maxsize)
        self._subs.add(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self._subs.discard(sub)

    @property
    def count(self) -> int:
        return len(self._subs)

    def publish_threadsafe(self, message: dict[str, Any]) -> None:
        """From any thread; returns at once."""
        with contextlib.suppress(RuntimeError):  # the event loop is closing: nobody listens any more
            self._loop.call_soon_threadsafe(self._publish, message)

    def _publish(self, message: dict[str, Any]) -> None:
        if not self._subs:
            return
        text = json.dumps(message)  # once, not once per watcher: 100 observers cost one serialisation
        for sub in list(self._subs):
            if sub.queue.full():
                sub.queue.get_nowait()
                sub.dropped += 1
                if sub.dropped in (1, 100, 1000):
                    log.warning("slow stream client: %d frames dropped", sub.dropped)
            sub.queue.put_nowait(text)
