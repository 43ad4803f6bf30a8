"""SQLite (WAL) storage of every sample and of the labelled recordings.

Samples arrive from the loop thread through a queue and are written in batches
by one writer thread, committed at least every 0.5 s, so a killed process loses
at most about a second of data and the loop never waits for the disk.
"""

from __future__ import annotations

import json
import logging
import queue
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("gantry.storage")

SCHEMA = """
CREATE TABLE IF NOT EXISTS samples (
    session_id TEXT NOT NULL, t_s REAL NOT NULL, x_m REAL NOT NULL, alpha_rad REAL NOT NULL, v REAL NOT NULL);
CREATE INDEX IF NOT EXISTS samples_by_time ON samples (session_id, t_s);
CREATE TABLE IF NOT EXISTS recordings (
    id INTEGER PRIMARY KEY AUTOINCREMENT, session_id TEXT NOT NULL, label TEXT NOT NULL, backend TEXT NOT NULL,
    sample_rate_hz REAL NOT NULL, t_start_s REAL NOT NULL, t_end_s REAL, controller TEXT NOT NULL,
    created_at REAL NOT NULL);
"""


class Storage:
    def __init__(self, path: Path, flush_s: float = 0.5) -> None:
        self.path = path
        self._flush_s = flush_s
        self._queue: queue.Queue[tuple[str, np.ndarray] | None] = queue.Queue()
        with self._connect() as db:
            db.executescript(SCHEMA)
        self._thread = threading.Thread(target=self._writer, name="gantry-writer", daemon=True)
        self._thread.start()

    def _connect(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.path, timeout=10, check_same_thread=False)
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=NORMAL")
        return db

    # ---- samples ------------------------------------------------------------------------------

    def put_samples(self, session_id: str, rows: np.ndarray) -> None:
        """Queue rows of (t_s, x_m, alpha_rad, v) for writing; returns at once."""
        self._queue.put((session_id, rows))

    def _writer(self) -> None:
        db = self._connect()
        pending: list[tuple[str, float, float, float, float]] = []
        last = time.monotonic()
        while True:
            try:
                item = self._queue.get(timeout=self._flush_s)
            except queue.Empty:
                item = ()  # type: ignore[assignment]
            if item is None:
                break
            if item:
                sid, rows = item
                pending.extend((sid, float(r[0]), float(r[1]), float(r[2]), float(r[3])) for r in rows)
            if pending and (time.monotonic() - last >= self._flush_s or len(pending) > 20_000):
                self._write(db, pending)
                pending, last = [], time.monotonic()
        if pending:
            self._write(db, pending)
        db.close()

    @staticmethod
    def _write(db: sqlite3.Connection, rows: list[tuple[str, float, float, float, float]]) -> None:
        try:
            with db:
                db.executemany("INSERT INTO samples VALUES (?, ?, ?, ?, ?)", rows)
        except sqlite3.Error:
            log.exception("could not write %d samples", len(rows))

    def flush(self, timeout_s: float = 5.0) -> None:
        """Wait until everything queued so far is on disk."""
        deadline = time.monotonic() + timeout_s
        while not self._queue.empty() and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(self._flush_s + 0.1)

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=10)

    # ---- recordings ---------------------------------------------------------------------------

    def start_recording(self, session_id: str, label: str, backend: str, sample_rate_hz: float, t_start_s: float,
                        controller: dict[str, Any]) -> int:
        with self._connect() as db:
            cur = db.execute(
                "INSERT INTO recordings (session_id, label, backend, sample_rate_hz, t_start_s, controller, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (session_id, label, backend, sample_rate_hz, t_start_s, json.dumps(controller), time.time()),
            )
            return int(cur.lastrowid or 0)

    def stop_recording(self, recording_id: int, t_end_s: float) -> None:
        with self._connect() as db:
            db.execute("UPDATE recordings SET t_end_s = ? WHERE id = ? AND t_end_s IS NULL", (t_end_s, recording_id))

    def recordings(self, session_id: str | None = None) -> list[dict[str, Any]]:
        with self._connect() as db:
            db.row_factory = sqlite3.Row
            sql = "SELECT * FROM recordings" + (" WHERE session_id = ?" if session_id else "") + " ORDER BY id"
            rows = db.execute(sql, (session_id,) if session_id else ()).fetchall()
        return [self._recording(dict(r)) for r in rows]

    def recording(self, recording_id: int) -> dict[str, Any] | None:
        with self._connect() as db:
            db.row_factory = sqlite3.Row
            row = db.execute("SELECT * FROM recordings WHERE id = ?", (recording_id,)).fetchone()
        return self._recording(dict(row)) if row else None

    @staticmethod
    def _recording(r: dict[str, Any]) -> dict[str, Any]:
        r["controller"] = json.loads(r["controller"])
        r["complete"] = r["t_end_s"] is not None
        return r

    def recording_samples(self, rec: dict[str, Any]) -> np.ndarray:
        """Rows (t_s, x_m, alpha_rad, v) of a recording, time measured from its start."""
        end = rec["t_end_s"] if rec["t_end_s"] is not None else float("inf")
        with self._connect() as db:
            rows = db.execute(
                "SELECT t_s, x_m, alpha_rad, v FROM samples WHERE session_id = ? AND t_s >= ? AND t_s < ? ORDER BY t_s",
                (rec["session_id"], rec["t_start_s"], end),
            ).fetchall()
        data = np.array(rows, dtype=float).reshape(-1, 4)
        data[:, 0] -= rec["t_start_s"]
        return data
