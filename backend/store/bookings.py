"""Bookings as rows: (id, rig, kind, owner_id, name, start, end), wall-clock seconds (``lab/bookings.py``)."""

from __future__ import annotations

import threading
from typing import Any

from .db import Database

Row = tuple[str, str, str, str, str, float, float]


class BookingRecords:
    def __init__(self, db: Database) -> None:
        self.db = db
        self._lock = threading.Lock()
        with self.db.connect() as con:  # "end" quoted: a word of PostgreSQL's own
            self.db.lock(con, "schema")
            con.execute('CREATE TABLE IF NOT EXISTS bookings (id TEXT PRIMARY KEY, rig TEXT, kind TEXT, owner_id TEXT, '
                        'name TEXT, start REAL, "end" REAL)')

    def add(self, row: Row) -> Row | None:
        """The booking added, or the rig's first other booking that shares any of its time (nothing added)."""
        _, rig, _, _, _, start, end = row
        with self._lock, self.db.connect() as con:
            self.db.lock(con, f"bookings:{rig}")  # no two replicas book the same slot at once
            other: Any = con.execute('SELECT * FROM bookings WHERE rig = ? AND start < ? AND "end" > ? ORDER BY start '
                                     'LIMIT 1', (rig, end, start)).fetchone()
            if other is not None:
                return tuple(other)
            con.execute("INSERT INTO bookings VALUES (?, ?, ?, ?, ?, ?, ?)", row)
        return None

    def since(self, since: float, rig: str | None = None) -> list[Row]:
        with self.db.connect() as con:
            rows = con.execute('SELECT * FROM bookings WHERE "end" > ?' + (" AND rig = ?" if rig else "") + " ORDER BY start",
                               (since, rig) if rig else (since,)).fetchall()
        return [tuple(r) for r in rows]

    def get(self, bid: str) -> Row | None:
        with self.db.connect() as con:
            r = con.execute("SELECT * FROM bookings WHERE id = ?", (bid,)).fetchone()
        return tuple(r) if r else None

    def delete(self, bid: str) -> None:
        with self._lock, self.db.connect() as con:
            con.execute("DELETE FROM bookings WHERE id = ?", (bid,))
