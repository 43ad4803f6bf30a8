"""A real websocket client (websockets' sync client) collecting a session's stream in a thread."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect


class Stream:
    def __init__(self, base: str, sid: str, token: str | None = None) -> None:
        url = base.replace("http", "ws", 1) + f"/api/sessions/{sid}/stream"
        # a short close: closing on a frozen or dead server must not wait websockets' 10 s for a close frame
        self._cm = connect(url, open_timeout=10, close_timeout=1)
        self.ws = self._cm.__enter__()
        self._closed = threading.Event()
        # the operator: the token as the first message, then heartbeats (every 0.1 s, twice the page's rate: this
        # client shares its process and its GIL with the server under test, which a browser never does)
        if token:
            self.ws.send(json.dumps({"type": "auth", "token": token}))
            threading.Thread(target=self._beat, daemon=True).start()
        self.messages: list[dict[str, Any]] = []
        self.t: list[float] = []
        self.x: list[float] = []
        self.alpha: list[float] = []
        self.v: list[float] = []
        self._lock = threading.RLock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _beat(self) -> None:
        while not self._closed.wait(0.1):
            try:
                self.ws.send('{"type": "heartbeat"}')
            except ConnectionClosed:
                return

    def _read(self) -> None:
        try:
            for raw in self.ws:
                msg = json.loads(raw)
                with self._lock:
                    self.messages.append(msg)
                    if msg["type"] == "samples":
                        self.t += msg["t_s"]
                        self.x += msg["x_m"]
                        self.alpha += msg["alpha_rad"]
                        self.v += msg["voltage_v"]
        except ConnectionClosed:
            pass

    def of(self, kind: str) -> list[dict[str, Any]]:
        with self._lock:
            return [m for m in self.messages if m["type"] == kind]

    def wait(self, predicate: Callable[[Stream], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if predicate(self):
                    return
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")

    def since(self, t0: float) -> tuple[list[float], list[float], list[float], list[float]]:
        with self._lock:
            idx = [i for i, t in enumerate(self.t) if t >= t0]
            return ([self.t[i] for i in idx], [self.x[i] for i in idx], [self.alpha[i] for i in idx],
                    [self.v[i] for i in idx])

    def close(self) -> None:
        self._closed.set()
        self._cm.__exit__(None, None, None)
        self._thread.join(timeout=5)


def stored_whole(c: httpx.Client, rid: str, timeout_s: float = 20.0) -> dict[str, Any]:
    """A recording once it is stored whole: complete, and as long as it was one writer's commit earlier (the
    writer commits at least every 0.5 s, and the rig says 'stopped' ahead of the last rows)."""
    deadline, last = time.monotonic() + timeout_s, None
    while True:
        data = c.get(f"/api/recordings/{rid}").json()
        if data["complete"] and last is not None and len(data["t_s"]) == len(last["t_s"]):
            return data
        assert time.monotonic() < deadline, ("the recording was never stored whole", len(data["t_s"]))
        last = data if data["complete"] else None
        time.sleep(0.6)
