"""Runs and lab notebooks in SQLite, beside the recordings (the same file; small writes, each committed)."""

from __future__ import annotations

import copy
import json
import threading
import time
from pathlib import Path
from typing import Any

from ..errors import finite
from .db import Database, database

SCHEMA = """
CREATE TABLE IF NOT EXISTS notebooks (id TEXT PRIMARY KEY, title TEXT NOT NULL, created_at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    id TEXT PRIMARY KEY, session_id TEXT NOT NULL, notebook_id TEXT, plan TEXT NOT NULL, params TEXT NOT NULL,
    state TEXT NOT NULL, progress REAL NOT NULL, t_start_s REAL, t_stimulus_s REAL, t_end_s REAL,
    prediction TEXT, result TEXT, recording_id TEXT, reason TEXT, created_at REAL NOT NULL, backend TEXT, rig_params TEXT);
CREATE INDEX IF NOT EXISTS runs_by_notebook ON runs (notebook_id, created_at);
CREATE INDEX IF NOT EXISTS runs_by_session ON runs (session_id, created_at);
CREATE TABLE IF NOT EXISTS calibrations (board TEXT NOT NULL, fitted TEXT NOT NULL, at REAL NOT NULL);
CREATE TABLE IF NOT EXISTS session_owners (session_id TEXT PRIMARY KEY, owner TEXT NOT NULL, created_at REAL NOT NULL);
"""
# a notebook's details, as a notebook without them has them (one JSON column: the report's settings grow)
NOTEBOOK_DEFAULTS: dict[str, Any] = {"section": "", "partners": [], "discussion": {}, "failed_runs": "appendix",
                                     "left_out": []}
JSON_FIELDS = ("params", "prediction", "result", "rig_params")
COLUMNS = ("id", "session_id", "notebook_id", "plan", "params", "state", "progress", "t_start_s", "t_stimulus_s",
           "t_end_s", "prediction", "result", "recording_id", "reason", "created_at", "backend", "rig_params")


class RunStore:
    def __init__(self, path: Path | Database) -> None:
        self.db = database(path)
        self._lock = threading.Lock()
        with self.db.connect() as db:
            self.db.lock(db, "schema")
            db.executescript(SCHEMA)
            if "owner" not in self.db.columns(db, "notebooks"):  # a data directory
                db.execute("ALTER TABLE notebooks ADD COLUMN owner TEXT NOT NULL DEFAULT ''")  # from before owners
            if "details" not in self.db.columns(db, "notebooks"):  # from before the report's details
                db.execute("ALTER TABLE notebooks ADD COLUMN details TEXT NOT NULL DEFAULT '{}'")

    def _connect(self) -> Any:
        """A connection for one transaction: committed (or rolled back) and closed at the block's end."""
        return self.db.connect()

    # ---- notebooks ---------------------------------------------------------------------------

    def create_notebook(self, nid: str, title: str, owner: str = "") -> dict[str, Any]:
        """A notebook; ``owner`` a student ("student:<id>": theirs and the instructor's) or "" (anyone's)."""
        nb = {"id": nid, "title": title, "created_at": time.time(), "owner": owner}
        with self._lock, self._connect() as db:
            db.execute("INSERT INTO notebooks (id, title, created_at, owner, details) VALUES (?, ?, ?, ?, '{}')",
                       (nid, title, nb["created_at"], owner))
        return self._notebook(nb | {"details": "{}"})

    @staticmethod
    def _notebook(row: Any) -> dict[str, Any]:
        """A notebook with its report's details (section, partners, discussion, the runs it leaves out) as fields."""
        nb = dict(row)
        details = json.loads(nb.pop("details", None) or "{}")
        return nb | copy.deepcopy(NOTEBOOK_DEFAULTS) | details

    def notebooks(self) -> list[dict[str, Any]]:
        with self._connect() as db:
            return [self._notebook(r) for r in db.execute("SELECT * FROM notebooks ORDER BY created_at")]

    def notebook(self, nid: str) -> dict[str, Any] | None:
        with self._connect() as db:
            row = db.execute("SELECT * FROM notebooks WHERE id = ?", (nid,)).fetchone()
        return self._notebook(row) if row else None

    def update_notebook(self, nid: str, changes: dict[str, Any]) -> dict[str, Any] | None:
        """Change the title or the report's details (a whole field at a time; ``discussion`` part by part)."""
        with self._lock, self._connect() as db:
            self.db.lock(db, f"notebook:{nid}")
            row = db.execute("SELECT * FROM notebooks WHERE id = ?", (nid,)).fetchone()
            if row is None:
                return None
            nb = self._notebook(row)
            details = {k: nb[k] for k in NOTEBOOK_DEFAULTS}
            for k, v in changes.items():
                if k == "discussion":
                    details["discussion"] = {**details["discussion"], **v}
                elif k in NOTEBOOK_DEFAULTS:
                    details[k] = v
            title = changes.get("title") or nb["title"]
            db.execute("UPDATE notebooks SET title = ?, details = ? WHERE id = ?", (title, json.dumps(details), nid))
        return nb | details | {"title": title}

    # ---- runs --------------------------------------------------------------------------------

    def save(self, run: dict[str, Any]) -> None:
        """Insert or replace the whole run (a handful of writes per run: start, each sweep point, the end)."""
        row = [json.dumps(finite(run[c])) if c in JSON_FIELDS else run.get(c) for c in COLUMNS]
        with self._lock, self._connect() as db:
            db.execute(f"INSERT OR REPLACE INTO runs ({', '.join(COLUMNS)}) VALUES ({', '.join('?' * len(COLUMNS))})",
                       row)

    @staticmethod
    def _run(row: Any) -> dict[str, Any]:
        r = dict(row)
        for c in JSON_FIELDS:
            r[c] = json.loads(r[c]) if r[c] is not None else None
        return r

    def run(self, rid: str) -> dict[str, Any] | None:
        with self._connect() as db:
            row = db.execute("SELECT * FROM runs WHERE id = ?", (rid,)).fetchone()
        return self._run(row) if row else None

    def runs(self, session_id: str | None = None, notebook_id: str | None = None) -> list[dict[str, Any]]:
        where, args = [], []
        if session_id:
            where.append("session_id = ?")
            args.append(session_id)
        if notebook_id:
            where.append("notebook_id = ?")
            args.append(notebook_id)
        sql = "SELECT * FROM runs" + (" WHERE " + " AND ".join(where) if where else "") + " ORDER BY created_at"
        with self._connect() as db:
            return [self._run(r) for r in db.execute(sql, args).fetchall()]

    # ---- whose a session's runs and recordings are ------------------------------------------

    def own(self, session_id: str, owner: str) -> None:
        """Record who opened a session ("student:<id>", "instructor:instructor", or a client's address): its runs
        and recordings are read by that rule, after the session itself is gone."""
        with self._lock, self._connect() as db:
            db.execute("INSERT OR IGNORE INTO session_owners (session_id, owner, created_at) VALUES (?, ?, ?)",
                       (session_id, owner, time.time()))

    def owners(self, session_ids: list[str] | None = None) -> dict[str, str]:
        """session id -> owner, of these sessions (or of all)."""
        with self._connect() as db:
            if session_ids is None:
                rows = db.execute("SELECT session_id, owner FROM session_owners").fetchall()
            else:
                ids = sorted(set(session_ids))
                if not ids:
                    return {}
                rows = db.execute(f"SELECT session_id, owner FROM session_owners WHERE session_id IN "
                                  f"({', '.join('?' * len(ids))})", ids).fetchall()
        return {r[0]: r[1] for r in rows}

    def latest_commission(self, board: str) -> dict[str, Any] | None:
        """The last finished commissioning run of this board: its result says whether the rig is ready."""
        with self._connect() as db:
            rows = db.execute("SELECT * FROM runs WHERE plan = 'commission' AND backend = 'quanser' AND state = 'done' "
                              "ORDER BY created_at DESC").fetchall()
        for row in rows:
            run = self._run(row)
            if (run["result"] or {}).get("board") == board:
                return run
        return None

    def save_calibration(self, board: str, fitted: dict[str, float]) -> None:
        """An accepted calibration: the board's model from now on (the last accepted one counts)."""
        with self._lock, self._connect() as db:
            db.execute("INSERT INTO calibrations VALUES (?, ?, ?)", (board, json.dumps(finite(fitted)), time.time()))

    def calibration(self, board: str) -> dict[str, Any] | None:
        with self._connect() as db:
            row = db.execute("SELECT * FROM calibrations WHERE board = ? ORDER BY at DESC LIMIT 1", (board,)).fetchone()
        return {"fitted": json.loads(row["fitted"]), "at": row["at"]} if row else None

    def interrupt_unfinished(self, reason: str) -> int:
        """At start-up: runs that a stopped server left running or queued are interrupted, not left hanging."""
        with self._lock, self._connect() as db:
            cur = db.execute("UPDATE runs SET state = 'interrupted', reason = ? WHERE state IN ('queued', 'running')",
                             (reason,))
            return cur.rowcount
