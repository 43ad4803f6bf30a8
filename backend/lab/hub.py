"""Fan-out from the control loop to websocket clients: one frame encoded per message for all of its watchers.

The loop thread never awaits a client. It hands each message to the event loop
(``call_soon_threadsafe``), where it is serialised once and, for a client on
this server's own websocket protocol (``web.serve.FramedWebSocket``), made into
one websocket frame that is written as the same bytes to every watcher's
socket: no task, queue or ASGI message per client.

A slow client never holds back the others, and is dropped to a lower rate:
once more than ``SLOW_BYTES`` wait unsent for it (about half a second of a
stream), it gets one samples frame in ``SLOW_EVERY`` (states and events all),
until it has taken everything; past ``STALLED_BYTES`` it gets nothing more
until it reads, but the newest ``KEPT`` of its other messages (states, events,
notices) are kept and written, in order, before anything else once it reads
again: a page that only learns its session's state from the stream must not
miss a trip while it was stalled. Each time it gets a samples frame after some were skipped,
a ``{"type": "dropped", "frames": n, "every": k}`` just ahead of it says how
many (``every``: 5 while it is slow, 1 once it has caught up). A client
on another ASGI server (no writer in its scope) keeps a bounded queue of its
own that loses its oldest frame when full.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
from typing import Any, Protocol

from websockets.frames import Frame, Opcode

log = logging.getLogger("gantry.hub")
SLOW_BYTES = 16 * 1024  # unsent for one client, beside the kernel's NOTSENT_LOWAT (16 KiB): ~0.5-1 s of a stream
STALLED_BYTES = 64 * 1024  # nothing more for it: a client that stopped reading costs this much memory at most
SLOW_EVERY = 5  # the slow rate: one samples frame in five (5 a second from a rig's 25)
KEPT = 64  # a stalled client's states, events and notices kept for it (the newest), a few KiB at most


class Writer(Protocol):
    """A client's socket that takes whole frames (``web.serve.FramedWebSocket``)."""

    def write_frame(self, frame: bytes) -> bool: ...

    def unsent_bytes(self) -> int: ...


def text_frame(text: str) -> bytes:
    """One unmasked text frame (a server's), as every client without extensions reads it."""
    return Frame(Opcode.TEXT, text.encode()).serialize(mask=False)


class Subscriber:
    def __init__(self, maxsize: int, writer: Writer | None = None) -> None:
        self.queue: asyncio.Queue[str] = asyncio.Queue(maxsize)  # (without a writer) JSON text, serialised once
        self.writer = writer
        self.dropped = 0
        self.told = 0  # of ``dropped``, what the client has been told
        self.slow = False
        self._n = 0  # samples frames since it became slow
        self.kept: collections.deque[bytes] = collections.deque(maxlen=KEPT)  # not samples, held while stalled

    def deliver(self, frame: bytes, samples: bool) -> None:
        """The rule for a slow client, then the frame (one write; never a wait)."""
        assert self.writer is not None
        unsent = self.writer.unsent_bytes()
        if self.slow and unsent == 0:
            self.slow = False
            log.info("stream client caught up: every frame again")
        elif not self.slow and unsent > SLOW_BYTES:
            self.slow, self._n = True, 0
            log.warning("slow stream client (%d bytes unsent): one samples frame in %d", unsent, SLOW_EVERY)
        if self.slow and samples:
            self._n += 1
        if unsent > STALLED_BYTES and not samples:
            self.kept.append(frame)  # for when it reads again
            return
        if unsent > STALLED_BYTES or (self.slow and samples and self._n % SLOW_EVERY):
            self.dropped += 1
            return
        while self.kept:
            self.writer.write_frame(self.kept.popleft())
        if self.dropped != self.told and samples:
            note = {"type": "dropped", "frames": self.dropped - self.told, "every": SLOW_EVERY if self.slow else 1}
            self.writer.write_frame(text_frame(json.dumps(note)))
            self.told = self.dropped
        self.writer.write_frame(frame)


class Hub:
    """Publishes to every subscriber of one session."""

    def __init__(self, loop: asyncio.AbstractEventLoop, maxsize: int = 64) -> None:
        self._loop = loop
        self._maxsize = maxsize
        self._subs: set[Subscriber] = set()

    def subscribe(self, writer: Writer | None = None) -> Subscriber:
        sub = Subscriber(self._maxsize, writer)
        self._subs.add(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self._subs.discard(sub)

    @property
    def count(self) -> int:
        return len(self._subs)

    @property
    def slow(self) -> int:
        """Subscribers dropped to the slow rate now."""
        return sum(s.slow for s in list(self._subs))

    def publish_threadsafe(self, message: dict[str, Any]) -> None:
        """From any thread; returns at once."""
        with contextlib.suppress(RuntimeError):  # the event loop is closing: nobody listens any more
            self._loop.call_soon_threadsafe(self._publish, message)

    def _publish(self, message: dict[str, Any]) -> None:
        if not self._subs:
            return
        text = json.dumps(message)  # once, not once per watcher: 100 observers cost one serialisation
        frame: bytes | None = None
        samples = message.get("type") == "samples"
        for sub in list(self._subs):
            if sub.writer is not None:
                frame = frame if frame is not None else text_frame(text)  # and one frame for all of them
                sub.deliver(frame, samples)
                continue
            if sub.queue.full():
                sub.queue.get_nowait()
                sub.dropped += 1
                if sub.dropped in (1, 100, 1000):
                    log.warning("slow stream client: %d frames dropped", sub.dropped)
            sub.queue.put_nowait(text)
