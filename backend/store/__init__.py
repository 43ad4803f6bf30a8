"""Where the lab's records live, and the only place with SQL: the database (SQLite or PostgreSQL),
recordings, runs and notebooks, people and bookings, as rows."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .bookings import BookingRecords
    from .db import Database
    from .people import PeopleRecords
    from .recordings import Storage
    from .runs import RunStore

_WHERE = {  # each public name, and the module it comes from
    "BookingRecords": ".bookings",
    "Database": ".db",
    "PeopleRecords": ".people",
    "RunStore": ".runs",
    "Storage": ".recordings",
}
__all__ = ["BookingRecords", "Database", "PeopleRecords", "RunStore", "Storage"]


def __getattr__(name: str) -> Any:
    """The public names, imported when first asked for (importing the package stays light)."""
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
