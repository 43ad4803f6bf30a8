"""Bookings of the board in advance: a time slot that is one person's, ahead of the queue.

Kept in the data directory's database (a restart keeps them). Times are wall-clock seconds (UTC); a slot
may not overlap another, lie in the past, start more than ``TERM_S`` ahead, or be longer than ``MAX_S``.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from pathlib import Path

from ..clock import REAL, Clock
from ..store.bookings import BookingRecords, Row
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
        self.records = BookingRecords(self.db)

    @staticmethod
    def _row(r: Row) -> Booking:
        return Booking(r[0], r[1], Principal(r[2], r[3], r[4]), r[5], r[6])  # type: ignore[arg-type]

    def add(self, rig: str, who: Principal, start: float, end: float) -> Booking:
        """A new booking; OverlapError if another one of the rig's shares any of its time."""
        b = Booking(secrets.token_urlsafe(12), rig, who, start, end)
        other = self.records.add((b.id, rig, who.kind, who.id, who.name, start, end))
        if other is not None:
            raise OverlapError(self._row(other))
        return b

    def list(self, rig: str | None = None, since: float | None = None) -> list[Booking]:
        since = self.clock.wall() if since is None else since
        return [self._row(r) for r in self.records.since(since, rig)]

    def get(self, bid: str) -> Booking | None:
        r = self.records.get(bid)
        return self._row(r) if r else None

    def cancel(self, bid: str) -> None:
        self.records.delete(bid)

    def now(self, rig: str, at: float | None = None) -> Booking | None:
        """The booking that holds the rig at this moment, if any."""
        at = self.clock.wall() if at is None else at
        return next((b for b in self.list(rig, at) if b.start <= at), None)

    def next_start(self, rig: str, who: Principal, at: float | None = None) -> float | None:
        """When the next booking of someone else begins (a turn granted now ends there)."""
        at = self.clock.wall() if at is None else at
        return next((b.start for b in self.list(rig, at) if b.start > at and b.owner != who), None)
