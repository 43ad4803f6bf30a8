"""A replay rig: a stored recording played at its own rate (1 kHz), with no physics and no motor.

``gantry-lab rig --backend replay --recording FILE`` (a recording's CSV, as
``GET /api/recordings/{id}?format=csv`` gives it) or ``--recording ID`` (a
recording stored in ``GANTRY_DATA_DIR``'s SQLite, or ``GANTRY_DATABASE``) registers a
rig that students watch like any other: a session opened on it streams the
recording's rows, in the rig's own chunks (40 rows every 40 ms), from its
first sample, and plays it again from the start when it ends (it loops, so a
class can watch it as long as it likes; the session time runs on). Nothing is
driven: every command that would drive the motor or close a loop is refused
with a 409 that says it is a recording. STOP and reset are accepted (there is
nothing to stop).

It is cheap (one thread, one chunk a message): ten of them stand in for ten rigs
on one core, which is what ``benchmarks/relay.py`` uses to measure the web
tier alone. ``Replay`` is the player (its time is a ``Clock``: a test runs it on
a virtual one); ``ReplayLink`` runs it on an event loop of its own for the agent,
behind the same surface as a ``RigLink``.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gantry_core.twin import RigConfig

from ..clock import REAL, Clock
from .errors import Refused
from .states import DRIVE

log = logging.getLogger("gantry.rig.replay")
CHUNK_ROWS = 40  # as a rig's loop sends them: 25 chunks a second at 1 kHz
ACCEPTED = frozenset({"stop", "reset", "heartbeat"})  # nothing is driven: there is nothing to stop


class RecordingError(ValueError):
    """A recording the replay rig cannot play (no such file or id, or no samples in it)."""


def load(spec: str, db: str | Path | None = None) -> tuple[np.ndarray, str, float]:
    """The rows (t_s, x_m, alpha_rad, v) of a recording, its label and its rate: ``spec`` is a CSV file (the
    recordings API's) or a recording's id in ``db`` (a SQLite file or a PostgreSQL URL)."""
    path = Path(spec)
    if path.is_file():
        try:
            rows = np.loadtxt(path, delimiter=",", comments="#", skiprows=_header_lines(path), ndmin=2)
        except ValueError as exc:
            raise RecordingError(f"{spec}: not a recording's CSV (t_s,x_m,alpha_rad,v): {exc}") from None
        label = path.stem
    elif db is None or (isinstance(db, Path) and not db.is_file()):
        raise RecordingError(f"{spec}: no such file (nor a stored recording: GANTRY_DATA_DIR or GANTRY_DATABASE has them)")
    else:
        from ..store.db import database
        from ..store.recordings import Storage

        store = Storage(database(db))
        try:
            rec = store.recording(spec)
            if rec is None:
                raise RecordingError(f"no recording {spec!r} in {db}")
            rows, label = store.recording_samples(rec), str(rec["label"])
        finally:
            store.close()
    if rows.ndim != 2 or rows.shape[1] != 4 or len(rows) < 2:
        raise RecordingError(f"{spec}: a recording needs two or more rows of t_s, x_m, alpha_rad, v")
    rows = rows - np.array([rows[0, 0], 0.0, 0.0, 0.0])  # its time from 0
    step = float(np.median(np.diff(rows[:, 0])))
    if not (np.isfinite(rows).all() and 1e-5 <= step <= 0.1):  # 10 Hz to 100 kHz, numbers throughout
        raise RecordingError(f"{spec}: its samples must be finite and 0.01 to 100 ms apart in t_s (the median "
                             f"spacing is {step * 1e3:g} ms)")
    rate = round(1.0 / step)
    return np.ascontiguousarray(rows, dtype=np.float64), label, float(rate)


def _header_lines(path: Path) -> int:
    with path.open() as f:
        return sum(1 for line, _ in zip(f, range(5), strict=False) if line.startswith(("#", "t_s")))


class Replay:
    """The sessions of a replay rig: ``handle`` answers what the agent passes down, ``out`` gets what the rig
    says (rows, states, replies), and each open session plays the recording on ``clock``."""

    def __init__(self, rows: np.ndarray, label: str, rate_hz: float, out: Callable[[dict[str, Any]], None],
                 clock: Clock = REAL, rig: RigConfig | None = None) -> None:
        self.rows, self.label, self.rate_hz, self.out, self.clock = rows, label, rate_hz, out, clock
        self.rig = rig or RigConfig()  # the limits the page draws (the rig the recording was made on, as configured)
        self.period_s = len(rows) / rate_hz  # one pass, then again from the start
        self._seq = itertools.count(1)
        self._playing: dict[str, asyncio.Task[None]] = {}
        self._t: dict[str, float] = {}
        self._state: dict[str, str] = {}

    def describe(self, sid: str) -> dict[str, Any]:
        return {"seq": next(self._seq), "id": sid, "backend": "replay", "state": self._state.get(sid, "closed"),
                "mode": "off", "t_s": self._t.get(sid, 0.0), "sample_rate_hz": self.rate_hz, "v_max": self.rig.v_max,
                "x_max_m": self.rig.x_max_m, "window_m": list(self.rig.window_m), "stops_m": list(self.rig.stops_m),
                "controller": {"type": "off"}, "recording": None,
                "lag_s": 0.0, "loop": {}, "commissioned": False, "samples": 0, "samples_late": 0, "lockstep": False,
                "hold": None, "imperfection": None, "kind": "ip02_spg",
                "replay": {"label": self.label, "duration_s": self.period_s, "loops": True}}

    def handle(self, msg: dict[str, Any]) -> None:
        """One message from the web servers (through the agent): requests answered with their ``re``."""
        op = msg.get("op")
        if op in ("hb", "operator", "operator_gone", "shutdown"):
            return
        try:
            body = {"ok": True, **self._answer(op, msg)}
        except Refused as exc:
            body = exc.wire()
        if "re" in msg:
            self.out({"re": msg["re"], **body})

    def _answer(self, op: Any, msg: dict[str, Any]) -> dict[str, Any]:
        sid = str(msg.get("sid", ""))
        if op == "open":
            self._state[sid], self._t[sid] = "idle", 0.0
            self._playing[sid] = asyncio.get_running_loop().create_task(self._play(sid))
            return {"session": self.describe(sid)}
        if sid not in self._playing:
            raise Refused(404, f"no session {sid!r} on this rig")
        if op == "close":
            self._playing.pop(sid).cancel()
            self._state[sid] = "closed"
            d = self.describe(sid)
            self.out({"type": "state", "sid": sid, **d})
            return {"session": d}
        if op == "command":
            kind = str((msg.get("cmd") or {}).get("type", ""))
            if kind not in ACCEPTED:
                what = "drive the motor or close a loop" if kind in DRIVE else f"run {kind!r}"
                raise Refused(409, f"this rig plays a recording ({self.label!r}): it cannot {what}; watch it, "
                                   "or open a session on a twin or a board to drive one")
            return {"accepted": kind, "warnings": ["a recording: nothing is driven"], "session": self.describe(sid)}
        raise Refused(422, f"unknown request {op!r}")

    def stop(self) -> None:
        for task in self._playing.values():
            task.cancel()

    async def _play(self, sid: str) -> None:
        """The recording's rows in chunks, each when its last row is due; the session's time runs on over loops."""
        n, start = len(self.rows), self.clock.now()
        dt, per_lap = 1.0 / self.rate_hz, -(-n // CHUNK_ROWS)
        for k in itertools.count():
            lap, i0 = divmod(k, per_lap)
            i0 *= CHUNK_ROWS
            chunk = self.rows[i0: i0 + CHUNK_ROWS].copy()
            chunk[:, 0] += lap * self.period_s
            await self.clock.sleep(start + (lap * n + i0 + len(chunk)) * dt - self.clock.now())
            self._t[sid] = float(chunk[-1, 0])
            self.out({"sid": sid, "type": "rows", "rows": chunk.tobytes(), "lag_s": 0.0, "wall_s": self.clock.wall()})


class ReplayLink:
    """A replay rig behind a ``RigLink``'s surface for the agent: ``post`` down, ``on_message`` up."""

    def __init__(self, rows: np.ndarray, label: str, rate_hz: float, on_message: Callable[[dict[str, Any]], None],
                 clock: Clock = REAL, rig: RigConfig | None = None) -> None:
        self.alive, self.ready, self.closed = True, False, False
        self.max_beat_gap_s = 0.0
        self.pid = os.getpid()  # no process of its own: the agent plays it
        self._loop = asyncio.new_event_loop()
        self.replay = Replay(rows, label, rate_hz, on_message, clock, rig)
        self._thread = threading.Thread(target=self._run, name="gantry-replay", daemon=True)
        self._thread.start()
        on_message({"type": "ready"})
        self.ready = True

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_forever()

    def post(self, msg: dict[str, Any], urgent: bool | None = None) -> None:
        with contextlib.suppress(RuntimeError):  # closing: nobody plays any more
            self._loop.call_soon_threadsafe(self.replay.handle, msg)

    def close(self, timeout_s: float = 2.0) -> None:
        if self.closed:
            return
        self.closed, self.alive = True, False
        self._loop.call_soon_threadsafe(self.replay.stop)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout_s)
        deadline = time.monotonic() + timeout_s
        while self._loop.is_running() and time.monotonic() < deadline:
            time.sleep(0.01)
