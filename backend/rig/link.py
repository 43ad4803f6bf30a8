"""The web server's side of a rig process: start it, talk to it, keep its heartbeat.

This is the one small interface between the web tier and a rig
(``request``/``post`` out, ``on_message`` in). It runs over a
``multiprocessing`` pipe today; a message broker can carry the same dicts
later. The event loop never blocks on the pipe: one sender thread writes, one
reader thread reads and hands replies to the waiting coroutines. Heartbeats
and STOP (``messages.urgent``) go out ahead of everything queued.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import pickle
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

from ..children import context, without_ctrl_c
from .errors import Refused
from .messages import urgent as is_urgent
from .worker import WorkerConfig, main

log = logging.getLogger("gantry.rig.link")
HEARTBEAT_S = 0.01  # the rig stops a driven motor after WorkerConfig.server_timeout_s of silence
_BEAT = pickle.dumps({"op": "hb"})  # made once: a beat is one write, the least a loaded process can do
REPLY_TIMEOUT_S = 2.0  # > session.COMMAND_DEADLINE_S: by then the rig has either run a command or cancelled it


class Link(Protocol):
    """What a session needs of its rig: a rig process here (RigLink) or an agent's through the broker."""

    alive: bool
    ready: bool
    max_beat_gap_s: float

    def post(self, msg: dict[str, Any]) -> None: ...

    async def request(self, msg: dict[str, Any], timeout_s: float = REPLY_TIMEOUT_S) -> dict[str, Any]: ...


class RigLink:
    def __init__(self, cfg: WorkerConfig, on_message: Callable[[dict[str, Any]], None], name: str = "rig",
                 relay: bool = False, beat_while: Callable[[], bool] | None = None,
                 start_method: str = "spawn") -> None:
        """``relay``: replies to requests not made here (a rig agent's, from the broker) go to ``on_message``
        too, and so does the rig's "ready". ``beat_while``: the heartbeat is sent only while it says so (an
        agent beats for its web servers while it hears them), so the rig's own server watch stops the motor.
        ``start_method``: how a twin's rig process starts (``children.START_METHODS``); a board's is always
        spawned, so that it sees the environment as it is now (its SDK's library path)."""
        ctx = context(start_method if cfg.kind == "sim" else "spawn")
        ours, theirs = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=main, args=(theirs, cfg), name=f"gantry-{name}", daemon=True)
        with without_ctrl_c():  # the rig stops when its server says so, motors off first: never on a Ctrl+C
            self.process.start()
        theirs.close()  # only the rig holds its end: when we die, it reads EOF at once
        self._conn = ours
        self._on_message = on_message
        self._relay, self._beat_while = relay, beat_while
        self._kind = cfg.kind
        self._asked = False  # anything posted to it yet (a request, an operator's beat)
        self._stopping = ""  # why the server is stopping (interrupt): a rig still warming up is asked nothing more
        self._ids = itertools.count(1)
        self._pending: Pending = {}
        self._queue: deque[dict[str, Any]] = deque()
        self._urgent: deque[dict[str, Any]] = deque()  # heartbeats and STOP: sent before anything queued
        self._cv = threading.Condition()
        self._write = threading.Lock()  # the sender and the heartbeat share the pipe
        self.closed = False
        self.alive = True
        # the rig process has imported and loaded its kernels (its first message): until then it is busy on
        # a core, and a board loop started beside it can be starved past its watchdog on a loaded machine
        self.ready = False
        self.max_beat_gap_s = 0.0  # the longest time between two heartbeats this side managed to send
        for target, what in ((self._send, "sender"), (self._read, "reader"), (self._beat, "heartbeat")):
            threading.Thread(target=target, name=f"gantry-{name}-{what}", daemon=True).start()

    # ---- out ---------------------------------------------------------------------------------

    def post(self, msg: dict[str, Any], urgent: bool | None = None) -> None:
        """Fire and forget (operator heartbeats); returns at once. ``urgent`` (a heartbeat, STOP: by default as
        ``messages.urgent`` says) goes ahead of everything queued."""
        with self._cv:
            self._asked = True
            (self._urgent if (is_urgent(msg) if urgent is None else urgent) else self._queue).append(msg)
            self._cv.notify()

    async def request(self, msg: dict[str, Any], timeout_s: float = REPLY_TIMEOUT_S) -> dict[str, Any]:
        """The rig's answer, or Refused: 409 when it does not answer in time (and then it has not acted)."""
        if not self.alive:
            raise Refused(503, "the rig process is not running")
        if self._stopping and not self.ready:
            raise Refused(503, self._stopping)
        return await ask(self._pending, next(self._ids), self.post, msg, timeout_s)

    def _send(self) -> None:
        while True:
            with self._cv:
                while not (self._urgent or self._queue) and not (self.closed and not self.process.is_alive()):
                    self._cv.wait(0.5)
                if not (self._urgent or self._queue):
                    return
                msg = (self._urgent or self._queue).popleft()
            try:
                with self._write:
                    self._conn.send(msg)
            except (OSError, ValueError):
                self.alive = False
                return

    def _beat(self) -> None:
        """Every 10 ms, straight onto the pipe (no queue, no second thread to wake)."""
        last = time.monotonic()
        while not self.closed and self.alive:
            if self._beat_while is not None and not self._beat_while():
                time.sleep(HEARTBEAT_S)
                last = time.monotonic()
                continue
            try:
                with self._write:
                    self._conn.send_bytes(_BEAT)
            except (OSError, ValueError):
                self.alive = False
                return
            now = time.monotonic()
            self.max_beat_gap_s = max(self.max_beat_gap_s, now - last)
            last = now
            time.sleep(HEARTBEAT_S)

    # ---- in ----------------------------------------------------------------------------------

    def _read(self) -> None:
        while True:
            try:
                msg = self._conn.recv()
            except (EOFError, OSError):
                break
            rid = msg.get("re")
            if rid is not None:
                entry = self._pending.get(rid)
                if entry is not None:
                    loop, fut = entry
                    loop.call_soon_threadsafe(resolve_reply, fut, msg)
                    continue
                if not self._relay:
                    continue
            if msg.get("type") == "ready":
                self.ready = True
                if not self._relay:
                    continue
            try:
                self._on_message(msg)
            except Exception:
                log.exception("message from the rig could not be handled")
        self.alive = False
        fail_pending(self._pending, "the rig process ended before it answered")
        if not self.closed:
            log.error("the rig process %s ended (exit code %s)", self.process.name, self.process.exitcode)
            with contextlib.suppress(Exception):
                self._on_message({"type": "rig_lost"})

    def interrupt(self, why: str) -> None:
        """Every request still waiting for this rig, and any made before it is warm, is answered 503 now (the
        server is stopping)."""
        self._stopping = why
        fail_pending(self._pending, why)

    def close(self, timeout_s: float = 5.0) -> None:
        """Ask the rig to stop (motors off, plants closed), then make sure the process is gone."""
        if self.closed:
            return
        self.closed = True
        if not self.ready and (self._kind != "quanser" or not self._asked):
            # still importing or loading its kernels (seconds, tens on a cold cache), it reads its channel only
            # once warm: a twin, or a board's rig asked nothing yet (no plant opened, no motor), is stopped now
            self.process.terminate()
        else:
            self.post({"op": "shutdown"})
        self.process.join(timeout_s)
        with self._cv:
            self._cv.notify_all()
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(2.0)
        self._conn.close()


Pending = dict[Any, tuple[asyncio.AbstractEventLoop, asyncio.Future[dict[str, Any]]]]


async def ask(pending: Pending, rid: Any, post: Callable[[dict[str, Any]], None], msg: dict[str, Any],
              timeout_s: float) -> dict[str, Any]:
    """Send ``msg`` as request ``rid`` and wait for the reply that a reader thread resolves in ``pending``."""
    loop = asyncio.get_running_loop()
    fut: asyncio.Future[dict[str, Any]] = loop.create_future()
    pending[rid] = (loop, fut)
    post({**msg, "re": rid})
    try:
        reply = await asyncio.wait_for(fut, timeout_s)
    except TimeoutError:
        raise Refused(409, "the rig did not answer in time: the command was not run") from None
    finally:
        pending.pop(rid, None)
    if not reply.get("ok"):
        raise Refused(int(reply.get("status", 500)), str(reply.get("msg", "")), str(reply.get("field", "")))
    return reply


def fail_pending(pending: Pending, why: str) -> None:
    """Nobody waits for an answer that cannot come: every request still waiting gets a 503 saying why."""
    for loop, fut in list(pending.values()):
        loop.call_soon_threadsafe(resolve_reply, fut, {"ok": False, "status": 503, "field": "", "msg": why})


def resolve_reply(fut: asyncio.Future[dict[str, Any]], msg: dict[str, Any]) -> None:
    if not fut.done():
        fut.set_result(msg)
