"""Can the lab's records be kept where the command line says? Checked before the server starts (light: no
psycopg until a PostgreSQL is named)."""

from __future__ import annotations

import sqlite3
from pathlib import Path


def unwritable(db: Path) -> str | None:
    """Why the SQLite file cannot be opened for writing, or None if it can."""
    try:
        with sqlite3.connect(db, timeout=2.0) as con:
            con.execute("CREATE TABLE IF NOT EXISTS _probe (x)")
            con.execute("DROP TABLE _probe")
    except sqlite3.Error as exc:
        return str(exc)
    return None


def unreachable(url: str) -> str | None:
    """Why the PostgreSQL at url cannot be reached (the first line of its error), or None if it can."""
    import psycopg

    try:
        psycopg.connect(url, connect_timeout=3).close()
    except psycopg.Error as exc:
        return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return None
