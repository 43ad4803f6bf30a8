"""A live session as the web server sees it: a proxy of the session in the rig process.

The server keeps what the web needs (observers, the operator's socket, the
rolling window of samples, recordings to store) and forwards every command to
the rig process, which decides. ``describe`` is the rig's latest word.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from gantry_core import GantryParams
from gantry_core.twin import RigConfig

from ..clock import REAL, Clock
from ..errors import LabError, NotFound, SessionStateError, Unreachable, unprocessable
from ..rig.errors import Refused
from ..rig.link import Link
from ..rig.loop import COMMAND_DEADLINE_S, State
from ..store.recordings import Storage
from .hub import Hub

log = logging.getLogger("gantry.session")
STREAM_SAMPLES_HZ = 250.0  # decimated from the loop rate for the browsers
WINDOW_S = 60.0  # the rolling window kept in memory: "save the last 60 s" (record with pre_s)

__all__ = ["WINDOW_S", "Session", "State", "raise_refused"]


def raise_refused(exc: Refused) -> None:
    if exc.status == 422:
        raise unprocessable(exc.field, exc.message) from None
    if exc.status == 409:
        raise SessionStateError(exc.message) from None
    raise {404: NotFound, 503: Unreachable}.get(exc.status, LabError)(exc.message) from None


class Session:
    def __init__(self, sid: str, token: str, link: Link, hub: Hub, storage: Storage, owner: str,
                 described: dict[str, Any], params: GantryParams | None = None, rig: RigConfig | None = None,
                 speed: float = 1.0, rig_id: str | None = None, mirror: bool = False, token_sha256: str = "",
                 clock: Clock = REAL) -> None:
        self.clock = clock  # its activity's and its runs' (the rig's samples keep the session's own time)
        self.id, self.token, self.link, self.hub, self.storage, self.owner = sid, token, link, hub, storage, owner
        # a remote rig's id (None: this server's own twin or board); a mirror is a session another replica
        # opened and this one serves too (watch, command): it knows only the token's hash and stores nothing
        self.rig_id, self.mirror = rig_id, mirror
        # the record a board's commissioning is kept under: a rig agent's board by its rig (None: the server's own)
        self.board_key = f"rig:{rig_id}" if rig_id and described.get("backend") == "quanser" else None
        self.token_sha256 = token_sha256 or hashlib.sha256(token.encode()).hexdigest()
        # what a run predicts with: the rig's own make-up and limits (never a client's overrides)
        self.params, self.rig = params or GantryParams(), rig or RigConfig()
        self.gaps: deque[tuple[float, float]] = deque(maxlen=100)
        self._desc = described
        self.t_samples_s = float(described["t_s"])  # the last sample that reached this server (a run's clock)
        self.backend = described["backend"]
        self.created_at = clock.wall()
        self.events: deque[dict[str, Any]] = deque(maxlen=100)
        self.events_seen = 0  # every event so far (the deque keeps the last 100): "what came after this point"
        self.operator_sockets = 0
        self._operated = False
        self.on_operated: Callable[[], None] | None = None  # a mirror tells the session's own replica
        self.last_activity = self.clock.now()
        self.recording: dict[str, Any] | None = None
        self.closed_why = ""  # why it closed when its rig or the broker closed it (not its operator)
        # windows to store by recording id, the recent stopped ones too: the rig sends "stopped" ahead of
        # the last rows
        self._storing: dict[str, tuple[float, float]] = {}
        self._window: deque[np.ndarray] = deque()
        self._rate = float(described["sample_rate_hz"])
        # 250 samples a second of the wall's clock: a twin run faster than real time is decimated more
        self._decimate = max(1, round(self._rate * speed / STREAM_SAMPLES_HZ))
        self.speed = speed  # session seconds per wall second (a run's time budget is in the wall's)

    @property
    def operated(self) -> bool:
        """An operator has shown up (a queue's turn passes on when nobody does)."""
        return self._operated

    @operated.setter
    def operated(self, value: bool) -> None:
        if value and not self._operated and self.on_operated is not None:
            self.on_operated()
        self._operated = value

    @property
    def on_board(self) -> bool:
        """A session on this server's own Quanser board (not a remote rig)."""
        return self.backend == "quanser" and self.rig_id is None

    def token_ok(self, given: str) -> bool:
        """The operator's token? Constant-time, on hashes (a mirror has only the hash), safe for any text."""
        digest = hashlib.sha256(given.encode("utf-8", "surrogateescape")).hexdigest()
        return hmac.compare_digest(digest, self.token_sha256)

    @property
    def state(self) -> State:
        return State(self._desc["state"])

    def describe(self) -> dict[str, Any]:
        return {**self._desc, "operator_connected": self.operator_sockets > 0, "observers": self.hub.count,
                "observers_slow": self.hub.slow, "created_at": self.created_at}

    # ---- from the rig (the link's reader thread) ---------------------------------------------

    def on_message(self, msg: dict[str, Any]) -> None:
        kind = msg["type"]
        if kind == "rows":
            if "loop" in msg:
                self._desc["loop"] = msg["loop"]
            self._on_rows(np.frombuffer(msg["rows"], dtype=np.float64).reshape(-1, 4), msg["lag_s"],
                          float(msg.get("wall_s", 0.0)))
            return
        if kind == "state":
            if self._newer(msg):
                self._desc = {k: v for k, v in msg.items() if k not in ("sid", "type")}
                self.hub.publish_threadsafe({"type": "state", **self.describe()})
            return
        if kind == "recording":
            self._on_recording(msg)
        elif kind == "gap":
            self.gaps.append((msg["t0_s"], msg["t1_s"]))
            if not self.mirror:
                self.storage.mark_gap(self.id, msg["t0_s"], msg["t1_s"])
        elif kind == "event":
            self._event({k: v for k, v in msg.items() if k != "sid"})
        self.hub.publish_threadsafe({k: v for k, v in msg.items() if k != "sid"})

    def _newer(self, snapshot: dict[str, Any]) -> bool:
        """Is this describe() of the rig's newer than ours? A command's reply reaches the event loop after the
        reader thread has handled what the rig sent after it (a 'centred, motor off' state, say): the older
        snapshot must not undo the newer one."""
        return int(snapshot.get("seq", 0)) > int(self._desc.get("seq", 0))

    def _on_rows(self, rows: np.ndarray, lag_s: float, rig_wall_s: float = 0.0) -> None:
        self.t_samples_s = float(rows[-1, 0])
        self._desc["t_s"] = float(rows[-1, 0])
        self._desc["lag_s"] = lag_s
        self._window.append(rows)
        while self._window and rows[-1, 0] - self._window[0][-1, 0] > WINDOW_S:
            self._window.popleft()
        self._store(rows)
        d = rows[:: self._decimate]
        self.hub.publish_threadsafe({"type": "samples", "t_s": d[:, 0].tolist(), "x_m": d[:, 1].tolist(),
                                     "alpha_rad": d[:, 2].tolist(), "voltage_v": d[:, 3].tolist(),
                                     "wall_time_s": self.clock.wall(), "rig_wall_time_s": rig_wall_s})

    def rows_between(self, t0: float, t1: float) -> np.ndarray:
        """Rows (t_s, x_m, alpha_rad, v) with t0 <= t_s <= t1 from the rolling window (the last 60 s)."""
        chunks = [r for r in list(self._window) if r[-1, 0] >= t0 and r[0, 0] <= t1]
        rows = np.concatenate(chunks) if chunks else np.zeros((0, 4))
        return rows[(rows[:, 0] >= t0 - 1e-9) & (rows[:, 0] <= t1 + 1e-9)]

    def _event(self, ev: dict[str, Any]) -> None:
        self.events.append(ev)
        self.events_seen += 1

    def events_since(self, seen: int) -> list[dict[str, Any]]:
        """The events after the first ``seen`` (as many of them as the deque still holds)."""
        new = self.events_seen - seen
        return list(self.events)[-new:] if new > 0 else []

    def gap_in(self, t0: float, t1: float) -> tuple[float, float] | None:
        return next(((a, b) for a, b in list(self.gaps) if b >= t0 and a <= t1), None)

    @staticmethod
    def _inside(rows: np.ndarray, windows: Iterable[tuple[float, float]]) -> np.ndarray:
        mask = np.zeros(len(rows), dtype=bool)
        for t0, t1 in windows:
            mask |= (rows[:, 0] >= t0) & (rows[:, 0] < t1)
        return mask

    def _store(self, rows: np.ndarray, done: Iterable[tuple[float, float]] = ()) -> None:
        """The rows inside a recording's window, less those inside ``done`` (windows stored already)."""
        if self.mirror:  # the replica that opened the session stores its recordings
            return
        keep = rows[self._inside(rows, self._storing.values()) & ~self._inside(rows, done)]
        if keep.size:
            self.storage.put_samples(self.id, keep)

    def _on_recording(self, msg: dict[str, Any]) -> None:
        rec = {k: v for k, v in msg.items() if k not in ("sid", "type", "state")}
        if self.mirror:
            self.recording = rec if msg["state"] == "started" else None
            return
        if msg["state"] == "started":
            self.recording = rec
            done = list(self._storing.values())  # an earlier recording the new one reaches back over
            self._storing[rec["id"]] = (rec["t_start_s"], rec["t_end_s"])
            while len(self._storing) > 8:
                self._storing.pop(next(iter(self._storing)))
            self.storage.start_recording(self.id, rec)
            for r in list(self._window):  # the part of the window that the recording reaches back to (pre_s)
                self._store(r, done)
        else:
            if self.recording and self.recording["id"] == rec["id"]:
                self.recording = None
            if rec["id"] in self._storing:
                self._storing[rec["id"]] = (self._storing[rec["id"]][0], rec["t_end_s"])
            self.storage.stop_recording(rec["id"], rec["t_end_s"])

    def on_rig_lost(self, detail: str = "the rig process ended; its own safety stopped the motor",
                    kind: str = "rig_lost") -> None:
        self._desc = {**self._desc, "state": State.CLOSED.value, "mode": "off"}
        self.closed_why = detail
        ev = {"type": "event", "kind": kind, "t_s": self._desc["t_s"], "detail": detail}
        self._event(ev)
        self.hub.publish_threadsafe(ev)
        self.hub.publish_threadsafe({"type": "state", **self.describe()})

    # ---- liveness ----------------------------------------------------------------------------

    def heartbeat(self, lease_s: float = 0.0) -> None:
        """A sign of the operator; lease_s asks the rig to excuse their absence that long (the twin only)."""
        self.last_activity = self.clock.now()
        self.link.post({"op": "operator", "sid": self.id, **({"lease_s": lease_s} if lease_s else {})})

    def operator_connected(self) -> None:
        self.operator_sockets += 1
        self.operated = True
        self.heartbeat()

    def operator_disconnected(self) -> None:
        self.operator_sockets -= 1
        if self.operator_sockets == 0:
            self.link.post({"op": "operator_gone", "sid": self.id})

    # ---- commands ----------------------------------------------------------------------------

    async def command(self, cmd: dict[str, Any]) -> dict[str, Any]:
        """Forward to the rig; its refusal becomes 409 / 422, its silence a 409 that says nothing ran."""
        if self.state is State.CLOSED:
            raise SessionStateError(f"session {self.id} is closed" + (f": {self.closed_why}" if self.closed_why else ""))
        self.last_activity = self.clock.now()
        try:
            reply = await self.link.request({"op": "command", "sid": self.id, "cmd": cmd,
                                             # the rig process reads the machine's monotonic clock: not ours
                                             "deadline": time.monotonic() + COMMAND_DEADLINE_S})
        except Refused as exc:
            raise_refused(exc)
        if self._newer(reply["session"]):
            self._desc = reply["session"]
        out = {"accepted": reply["accepted"], "warnings": reply["warnings"], "session": self.describe()}
        if "t_applied_s" in reply:  # the sample the command took effect at, and the state just after it
            out |= {"t_applied_s": reply["t_applied_s"], "state_applied": reply["state_applied"]}
        if "watchdog" in reply:  # commissioning's watchdog test
            out["watchdog"] = reply["watchdog"]
        return out

    async def close(self) -> None:
        if self.state is State.CLOSED:
            return
        try:
            reply = await self.link.request({"op": "close", "sid": self.id}, timeout_s=10.0)
            self._desc = reply["session"]
        except Refused:
            self._desc = {**self._desc, "state": State.CLOSED.value}
        if self.recording and not self.mirror:
            self.storage.stop_recording(self.recording["id"], self._desc["t_s"])
            self.recording = None
        self.hub.publish_threadsafe({"type": "state", **self.describe()})
