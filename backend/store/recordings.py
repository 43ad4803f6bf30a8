"""Storage of recordings (SQLite in WAL mode, or PostgreSQL): their metadata, their samples, and the gaps in them.

Only what is being recorded is stored (the rolling window lives in memory).
Writes come from the web server's side of the rig channel through one writer
thread. Samples wait in a bounded buffer: a stalled disk or a locked database
makes the writer drop the oldest chunks and mark a gap in the recording, never
wait upstream. Recording metadata (start, stop, gaps) is never dropped: it is
retried until the database takes it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .db import Database, broken, database
from .db import Error as DbError

log = logging.getLogger("gantry.storage")

SCHEMA = """
CREATE TABLE IF NOT EXISTS samples (
    session_id TEXT NOT NULL, t_s REAL NOT NULL, x_m REAL NOT NULL, alpha_rad REAL NOT NULL, v REAL NOT NULL);
CREATE INDEX IF NOT EXISTS samples_by_time ON samples (session_id, t_s);
CREATE TABLE IF NOT EXISTS recordings (
    id TEXT PRIMARY KEY, session_id TEXT NOT NULL, label TEXT NOT NULL, backend TEXT NOT NULL,
    sample_rate_hz REAL NOT NULL, t_start_s REAL NOT NULL, t_end_s REAL, controller TEXT NOT NULL,
    created_at REAL NOT NULL, plan TEXT);
CREATE TABLE IF NOT EXISTS gaps (session_id TEXT NOT NULL, t0_s REAL NOT NULL, t1_s REAL NOT NULL);
"""
MAX_PENDING_CHUNKS = 2_000  # ~80 s of one session's samples at 1 kHz in 40-sample chunks (~2.6 MB)


def _migrate(store: Database, db: Any) -> None:
    """Recordings of the first release had integer ids: keep them, as text (a SQLite data directory only:
    PostgreSQL came later)."""
    if store.postgres:
        return
    cols = db.execute("PRAGMA table_info(recordings)").fetchall()
    if cols and cols[0][1] == "id" and cols[0][2].upper() == "INTEGER":
        db.executescript("ALTER TABLE recordings RENAME TO recordings_v1;")
        db.executescript(SCHEMA)
        db.execute("INSERT INTO recordings (id, session_id, label, backend, sample_rate_hz, t_start_s, t_end_s, "
                   "controller, created_at) SELECT CAST(id AS TEXT), session_id, label, backend, sample_rate_hz, "
                   "t_start_s, t_end_s, controller, created_at FROM recordings_v1")
        db.execute("DROP TABLE recordings_v1")
        db.commit()
    elif cols and "plan" not in {c[1] for c in cols}:  # before runs: a recording had no plan
        db.execute("ALTER TABLE recordings ADD COLUMN plan TEXT")
        db.commit()


def _coalesce(ops: list[tuple[str, tuple[Any, ...]]], join_s: float = 0.1) -> list[tuple[str, tuple[Any, ...]]]:
    """Gaps of one session that touch (within join_s) become one gap; other operations keep their order."""
    out: list[tuple[str, tuple[Any, ...]]] = []
    open_gap: dict[str, int] = {}
    for kind, args in ops:
        if kind == "gap":
            sid, t0, t1 = args
            i = open_gap.get(sid)
            if i is not None and t0 <= out[i][1][2] + join_s:
                out[i] = ("gap", (sid, min(out[i][1][1], t0), max(out[i][1][2], t1)))
                continue
            open_gap[sid] = len(out)
        out.append((kind, args))
    return out


class Storage:
    def __init__(self, path: Path | Database, flush_s: float = 0.5, max_pending_chunks: int = MAX_PENDING_CHUNKS) -> None:
        self.db = database(path)
        self._max = max_pending_chunks
        self._flush_s = flush_s
        self._samples: deque[tuple[str, np.ndarray]] = deque()
        self._ops: deque[tuple[str, tuple[Any, ...]]] = deque()
        lock = threading.RLock()
        self._cv = threading.Condition(lock)  # the writer waits on it for work
        # what settle() waits on: items (chunks and operations) handed to the writer, and those it is done with
        # (written, or past the buffer's bound made a gap). A count, not an empty queue: a server that records
        # all the time never has an empty one
        self._settled = threading.Condition(lock)
        self._queued = self._finished = 0
        self._failing = False  # the writer's last try failed (a database that does not answer): nobody waits
        self._closing = False
        self.dropped_chunks = 0
        with self.db.connect() as db:  # (the file's WAL mode is set by its first connect)
            self.db.lock(db, "schema")
            _migrate(self.db, db)
            db.executescript(SCHEMA)
        self._thread = threading.Thread(target=self._writer, name="gantry-writer", daemon=True)
        self._thread.start()

    def _connect(self, timeout_s: float = 10.0, persistent: bool = False) -> Any:
        db = self.db.raw(timeout_s, persistent)
        db.execute("PRAGMA synchronous=NORMAL")
        return db

    # ---- writes (any thread; all return at once) ---------------------------------------------

    def put_samples(self, session_id: str, rows: np.ndarray) -> None:
        """Queue rows of (t_s, x_m, alpha_rad, v); when the buffer is full the oldest chunk becomes a gap."""
        with self._cv:
            self._samples.append((session_id, rows.copy()))
            self._queued += 1
            self._bound()
            self._cv.notify()

    def _bound(self) -> None:
        """Past the bound the oldest chunks become a gap (with self._cv held)."""
        while len(self._samples) > self._max:
            sid, old = self._samples.popleft()
            self.dropped_chunks += 1
            self._ops.append(("gap", (sid, float(old[0, 0]), float(old[-1, 0]))))
            self._queued += 1
            self._finished += 1
            self._settled.notify_all()

    def _op(self, kind: str, args: tuple[Any, ...]) -> None:
        with self._cv:
            self._ops.append((kind, args))
            self._queued += 1
            self._cv.notify()

    def start_recording(self, session_id: str, rec: dict[str, Any]) -> None:
        self._op("start", (rec["id"], session_id, rec["label"], rec["backend"], rec["sample_rate_hz"],
                           rec["t_start_s"], json.dumps(rec["controller"]), time.time(),
                           json.dumps(rec["plan"]) if rec.get("plan") else None))

    def stop_recording(self, recording_id: str, t_end_s: float) -> None:
        self._op("stop", (t_end_s, recording_id))

    def mark_gap(self, session_id: str, t0_s: float, t1_s: float) -> None:
        self._op("gap", (session_id, t0_s, t1_s))

    # ---- the writer thread -------------------------------------------------------------------

    SQL: ClassVar[dict[str, str]] = {
        "start": "INSERT OR IGNORE INTO recordings (id, session_id, label, backend, sample_rate_hz, t_start_s, "
                 "controller, created_at, plan) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        "stop": "UPDATE recordings SET t_end_s = ? WHERE id = ? AND t_end_s IS NULL",
        "gap": "INSERT INTO gaps VALUES (?, ?, ?)",
    }

    def _writer(self) -> None:
        db: Any = None
        backoff_s = 0.25
        while True:
            if db is None:  # a database that cannot be opened now is tried again, with backoff: the buffer's
                try:        # bound holds meanwhile, and what it drops is a gap
                    db = self._connect(timeout_s=1.0, persistent=True)
                    if backoff_s > 0.25:
                        log.warning("storage has its database again: writing what it kept")
                    backoff_s = 0.25
                except DbError as exc:
                    self._fail()
                    if backoff_s == 0.25:
                        log.warning("storage cannot open its database (%s): trying again", exc)
                    if self._closing and not self._ops:
                        break
                    time.sleep(backoff_s)
                    backoff_s = min(2.0, backoff_s * 2)  # (what it waits for back is lost meanwhile)
                    with self._cv:
                        self._bound()
                    continue
            with self._cv:
                if not (self._samples or self._ops or self._closing):
                    self._cv.wait(self._flush_s)
                ops = list(self._ops)
                self._ops.clear()
                chunks = list(self._samples)
                self._samples.clear()
                closing = self._closing
            if (ops or chunks) and self._write(db, _coalesce(ops), chunks):
                with self._cv:
                    self._finished += len(ops) + len(chunks)
                    self._failing = False
                    self._settled.notify_all()
            elif ops or chunks:
                self._fail()
                if broken(db):  # the server went away (restarted): a new connection, not this dead one again
                    log.warning("storage lost its database connection: reconnecting")
                    with contextlib.suppress(*DbError):
                        db.close()
                    db, backoff_s = None, 0.5
                continue
            if closing and not (self._ops or self._samples):
                break
            if ops or chunks:
                time.sleep(0.05)  # batch: a commit per ~50 ms at most
        if db is not None:
            db.close()

    def _write(self, db: Any, ops: list[tuple[str, tuple[Any, ...]]],
               chunks: list[tuple[str, np.ndarray]]) -> bool:
        try:
            with db:
                for kind, args in ops:
                    db.execute(self.SQL[kind], args)
                for sid, rows in chunks:
                    db.executemany("INSERT INTO samples VALUES (?, ?, ?, ?, ?)",
                                   [(sid, *map(float, r)) for r in rows])
            return True
        except DbError as exc:
            # everything goes back, oldest first, to be retried; only what overflows the bound is lost (a gap)
            log.warning("storage busy (%s): %d chunk(s) kept for a retry", exc, len(chunks))
            with self._cv:
                self._ops.extendleft(reversed(ops))
                self._samples.extendleft(reversed(chunks))
                self._bound()
            time.sleep(0.2)
            return False

    def settle(self, timeout_s: float = 2.0) -> bool:
        """Wait until everything handed to the writer before this call is on disk (or, past the buffer's bound,
        a gap): a read after it sees a recording that has just stopped whole, with its end. False if that did
        not happen within ``timeout_s`` (a database that does not answer: the read then says so itself)."""
        with self._cv:
            mark = self._queued
            self._settled.wait_for(lambda: self._finished >= mark or self._failing, timeout_s)
            return self._finished >= mark

    def _fail(self) -> None:
        """The writer could not write: a settle() waiting returns now (its read will meet the same database, and
        answer 503 as every route does, not 2 s later)."""
        with self._cv:
            self._failing = True
            self._settled.notify_all()

    def close(self) -> None:
        with self._cv:
            self._closing = True
            self._cv.notify()
        self._thread.join(timeout=15)

    # ---- reads -------------------------------------------------------------------------------

    def recordings(self, session_id: str | None = None) -> list[dict[str, Any]]:
        with self.db.connect() as db:
            sql = "SELECT * FROM recordings" + (" WHERE session_id = ?" if session_id else "") + " ORDER BY created_at"
            rows = db.execute(sql, (session_id,) if session_id else ()).fetchall()
            return [self._recording(db, dict(r)) for r in rows]

    def recording(self, recording_id: str) -> dict[str, Any] | None:
        with self.db.connect() as db:
            row = db.execute("SELECT * FROM recordings WHERE id = ?", (recording_id,)).fetchone()
            return self._recording(db, dict(row)) if row else None

    @staticmethod
    def _recording(db: Any, r: dict[str, Any]) -> dict[str, Any]:
        r["controller"] = json.loads(r["controller"])
        r["plan"] = json.loads(r["plan"]) if r.get("plan") else None  # the run that made it, with its parameters
        r["complete"] = r["t_end_s"] is not None
        end = r["t_end_s"] if r["t_end_s"] is not None else float("inf")
        gaps = db.execute("SELECT t0_s, t1_s FROM gaps WHERE session_id = ? AND t1_s >= ? AND t0_s <= ? ORDER BY t0_s",
                          (r["session_id"], r["t_start_s"], end)).fetchall()
        r["gaps"] = [[max(a, r["t_start_s"]) - r["t_start_s"], min(b, end) - r["t_start_s"]] for a, b in gaps]
        return r

    def recording_samples(self, rec: dict[str, Any]) -> np.ndarray:
        """Rows (t_s, x_m, alpha_rad, v) of a recording, time measured from its start."""
        end = rec["t_end_s"] if rec["t_end_s"] is not None else float("inf")
        with self.db.connect() as db:
            rows = db.execute(
                "SELECT t_s, x_m, alpha_rad, v FROM samples WHERE session_id = ? AND t_s >= ? AND t_s < ? ORDER BY t_s",
                (rec["session_id"], rec["t_start_s"], end),
            ).fetchall()
        data = np.array(rows, dtype=float).reshape(-1, 4)
        data[:, 0] -= rec["t_start_s"]
        return data
