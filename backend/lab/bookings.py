"""Bookings of the board in advance: a time slot that is one person's, ahead of the queue.

Kept in the data directory's database (a restart keeps them). Times are wall-clock seconds (UTC); a slot
may not overlap another, lie in the past, start more than ``TERM_S`` ahead, or be longer than ``MAX_S``.
"""

from __future__ import annotations

import secrets
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..clock import REAL, Clock
from ..store.db import Database, database
from .people import Principal

MAX_S = 4 * 3600.0
TERM_S = 120 * 86400.0  # a booking starts within a term (about 17 weeks) from now: not in the year 9999
MAX_AHEAD = 2  # a student's bookings to come at once (the instructor's are not counted)


@dataclass(frozen=True)
class Booking:
    id: str
    rig: str
    owner: Principal
    start: float
    end: float

    def wire(self) -> dict[str, object]:
        return {"id": self.id, "rig": self.rig, "start": self.start, "end": self.end,
                "owner": {"kind": self.owner.kind, "id": self.owner.id, "name": self.owner.name}}


class OverlapError(Exception):
    def __init__(self, other: Booking) -> None:
        super().__init__(other)
        self.other = other


class Bookings:
    def __init__(self, db_path: Path | Database, clock: Clock = REAL) -> None:
        self.clock = clock  # "now" (the wall's: the replicas share it) when a caller names no time
        self.db = database(db_path)
        self._lock = threading.Lock()
        with self._connect() as db:  # "end" quoted: a word of PostgreSQL's own
            self.db.lock(db, "schema")
            db.execute('CREATE TABLE IF NOT EXISTS bookings (id TEXT PRIMARY KEY, rig TEXT, kind TEXT, owner_id TEXT, '
                       'name TEXT, start REAL, "end" REAL)')

    def _connect(self) -> Any:
        return self.db.connect()

    @staticmethod
    def _row(r: tuple[str, str, str, str, str, float, float]) -> Booking:
        return Booking(r[0], r[1], Principal(r[2], r[3], r[4]), r[5], r[6])  # type: ignore[arg-type]

    def add(self, rig: str, who: Principal, start: float, end: float) -> Booking:
        """A new booking; OverlapError if another one of the rig's shares any of its time."""
        with self._lock, self._connect() as db:
            self.db.lock(db, f"bookings:{rig}")  # no two replicas book the same slot at once
            other = db.execute('SELECT * FROM bookings WHERE rig = ? AND start < ? AND "end" > ? ORDER BY start LIMIT 1',
                               (rig, end, start)).fetchone()
            if other is not None:
                raise OverlapError(self._row(other))
            b = Booking(secrets.token_urlsafe(12), rig, who, start, end)
            db.execute("INSERT INTO bookings VALUES (?, ?, ?, ?, ?, ?, ?)",
                       (b.id, rig, who.kind, who.id, who.name, start, end))
        return b

    def list(self, rig: str | None = None, since: float | None = None) -> list[Booking]:
        since = self.clock.wall() if since is None else since
        with self._connect() as db:
            rows = db.execute('SELECT * FROM bookings WHERE "end" > ?' + (" AND rig = ?" if rig else "") + " ORDER BY start",
                              (since, rig) if rig else (since,)).fetchall()
        return [self._row(r) for r in rows]

    def get(self, bid: str) -> Booking | None:
        with self._connect() as db:
            r = db.execute("SELECT * FROM bookings WHERE id = ?", (bid,)).fetchone()
        return self._row(r) if r else None

    def cancel(self, bid: str) -> None:
        with self._lock, self._connect() as db:
            db.execute("DELETE FROM bookings WHERE id = ?", (bid,))

    def now(self, rig: str, at: float | None = None) -> Booking | None:
        """The booking that holds the rig at this moment, if any."""
        at = self.clock.wall() if at is None else at
        return next((b for b in self.list(rig, at) if b.start <= at), None)

    def next_start(self, rig: str, who: Principal, at: float | None = None) -> float | None:
        """When the next booking of someone else begins (a turn granted now ends there)."""
        at = self.clock.wall() if at is None else at
        return next((b.start for b in self.list(rig, at) if b.start > at and b.owner != who), None)
