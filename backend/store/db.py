"""Where the lab's records live: SQLite (a file in the data directory, the embedded default) or PostgreSQL
(``--database postgresql://…``), which several web replicas share.

The stores write one SQL, SQLite's, with ``?`` placeholders; on PostgreSQL each
statement is translated once (and cached): placeholders, ``REAL`` (PostgreSQL's
is 4 bytes: a sample time would lose its milliseconds) to ``DOUBLE PRECISION``,
``BLOB`` to ``BYTEA``, SQLite's ``INSERT OR REPLACE``/``OR IGNORE`` to
``ON CONFLICT``. Rows answer by index and by column name on both, as
``sqlite3.Row`` does. ``PRAGMA`` statements are SQLite's alone and skipped.

A PostgreSQL that goes away (restarted, a network cut) is a ``Unavailable``
error within ``POOL_WAIT_S``, never a long wait: the pool checks a connection
before it lends it (a dead one is dropped, not handed out) and makes new ones
in the background with backoff until the server is back; the web layer maps
the error to 503 with ``Retry-After``.
"""

from __future__ import annotations

import functools
import re
import sqlite3
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import psycopg
import psycopg_pool

Error = (sqlite3.Error, psycopg.Error, psycopg_pool.PoolTimeout)
# the database does not answer now (down, restarting, cut off): try again in a moment
Unavailable = (psycopg.OperationalError, psycopg_pool.PoolTimeout)
POOL_WAIT_S = 0.8  # the longest a request waits for a PostgreSQL connection (then a 503, not a 10 s hang)
DOWN_WAIT_S = 0.1  # ... while the last one found it down (the pool's own reconnects bring it back)


class Row(tuple[Any, ...]):
    """A PostgreSQL row that answers like sqlite3.Row: r[0], r["name"], dict(r)."""

    names: tuple[str, ...] = ()

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str):
            return tuple.__getitem__(self, self.names.index(key))
        return tuple.__getitem__(self, key)

    def keys(self) -> tuple[str, ...]:
        return self.names


@functools.lru_cache(maxsize=512)
def translate(sql: str) -> str:
    """SQLite's SQL as PostgreSQL's (the few forms the stores use)."""
    out = sql.replace("%", "%%").replace("?", "%s")
    out = re.sub(r"\bREAL\b", "DOUBLE PRECISION", out)
    out = re.sub(r"\bBLOB\b", "BYTEA", out)
    m = re.match(r"\s*INSERT OR REPLACE INTO (\w+) \(([^)]*)\)", out)
    if m:  # every table the stores replace into has its key first
        cols = [c.strip() for c in m.group(2).split(",")]
        sets = ", ".join(f"{c} = EXCLUDED.{c}" for c in cols[1:])
        out = out.replace("INSERT OR REPLACE INTO", "INSERT INTO", 1) + f" ON CONFLICT ({cols[0]}) DO UPDATE SET {sets}"
    if re.match(r"\s*INSERT OR IGNORE INTO", out):
        out = out.replace("INSERT OR IGNORE INTO", "INSERT INTO", 1) + " ON CONFLICT DO NOTHING"
    return out


class Cursor:
    def __init__(self, cur: Any) -> None:
        self._cur = cur
        self.rowcount = cur.rowcount

    def _row(self, values: Any) -> Any:
        if values is None:
            return None
        row = Row(values)
        row.names = tuple(d.name for d in self._cur.description)
        return row

    def fetchone(self) -> Any:
        return self._row(self._cur.fetchone()) if self._cur.description else None

    def fetchall(self) -> list[Any]:
        return [self._row(v) for v in self._cur.fetchall()] if self._cur.description else []

    def __iter__(self) -> Iterator[Any]:
        return iter(self.fetchall())


class PgConnection:
    """A psycopg connection that takes the stores' SQLite SQL."""

    def __init__(self, con: Any, persistent: bool = False) -> None:
        self._con = con
        self._persistent = persistent  # a writer thread's own connection: kept open across its transactions
        self.row_factory: Any = None  # what sqlite3 code sets; rows always answer by name here

    def __enter__(self) -> PgConnection:
        return self

    def __exit__(self, kind: Any, *_: Any) -> None:
        """As ``with sqlite3_connection:`` does: commit, or roll back on an exception; then closed (unless
        persistent: SQLite's connection is closed when it is collected, a server's must be closed now)."""
        if kind is None:
            self._con.commit()
        elif not self.broken:  # (a dead connection has nothing to roll back, and would hide the error)
            self._con.rollback()
        if not self._persistent:
            self._con.close()

    def execute(self, sql: str, args: Sequence[Any] = ()) -> Cursor:
        if sql.lstrip().upper().startswith("PRAGMA"):
            return Cursor(self._con.cursor())
        return Cursor(self._con.execute(translate(sql), tuple(args)))

    def executemany(self, sql: str, rows: Any) -> None:
        with self._con.cursor() as cur:
            cur.executemany(translate(sql), [tuple(r) for r in rows])

    def executescript(self, script: str) -> None:
        for stmt in (s.strip() for s in script.split(";")):
            if stmt:
                self.execute(stmt)

    def commit(self) -> None:
        self._con.commit()

    def rollback(self) -> None:
        self._con.rollback()

    def close(self) -> None:
        self._con.close()

    @property
    def broken(self) -> bool:
        """The server went away under this connection: a new one is needed (PostgreSQL restarted)."""
        return bool(self._con.closed or self._con.broken)


def broken(db: Any) -> bool:
    """A connection that cannot be used again (SQLite's never are)."""
    return isinstance(db, PgConnection) and db.broken


class Database:
    """A SQLite file, or a PostgreSQL URL."""

    def __init__(self, target: Path | str) -> None:
        self.url = target if isinstance(target, str) and target.startswith(("postgresql://", "postgres://")) else None
        self.path = None if self.url else Path(target)
        self._wal = threading.Lock()
        self._wal_set = bool(self.url)
        self._pool: psycopg_pool.ConnectionPool | None = None  # PostgreSQL's connections, opened at first use
        self._down = False  # the last transaction found PostgreSQL gone: the next waits less for a connection

    @property
    def postgres(self) -> bool:
        return self.url is not None

    def __str__(self) -> str:
        return re.sub(r"//[^@/]*@", "//…@", self.url) if self.url else str(self.path)

    def raw(self, timeout_s: float = 10.0, persistent: bool = False) -> Any:
        """A connection that takes the stores' SQL; ``with`` it is one transaction, as with sqlite3's."""
        if self.url:
            return PgConnection(psycopg.connect(self.url, connect_timeout=max(1, int(timeout_s))), persistent)
        assert self.path is not None
        db = sqlite3.connect(self.path, timeout=timeout_s, check_same_thread=False)
        db.execute(f"PRAGMA busy_timeout = {int(timeout_s * 1000)}")
        db.row_factory = sqlite3.Row
        return db

    def _set_wal(self) -> None:
        """SQLite's file in WAL mode, once, with the long timeout of a store's first transaction: switching needs
        the file to itself, and a writer thread that tried it with its 1 s timeout, beside the other stores'
        first transactions, found the database locked (CI)."""
        with self._wal:
            if not self._wal_set:
                db = self.raw(10.0)
                try:
                    db.execute("PRAGMA journal_mode=WAL")
                finally:
                    db.close()
                self._wal_set = True

    @contextmanager
    def connect(self, timeout_s: float = 10.0) -> Iterator[Any]:
        """One transaction, and the connection closed after it (SQLite's ``with con:`` alone never closes; a
        PostgreSQL connection goes back to the pool)."""
        if self.url:
            try:
                with self._pg().connection(timeout=min(timeout_s, DOWN_WAIT_S if self._down else POOL_WAIT_S)) as con:
                    pg = PgConnection(con, persistent=True)
                    with pg:
                        yield pg
            except Unavailable:
                self._down = True
                raise
            self._down = False
            return
        self._set_wal()
        db = self.raw(timeout_s)
        try:
            with db:
                yield db
        finally:
            if not self.url:
                db.close()

    def _pg(self) -> psycopg_pool.ConnectionPool:
        with self._wal:
            if self._pool is None:
                assert self.url is not None
                # checked before each loan: after a restart, the pool's old connections are dead
                self._pool = psycopg_pool.ConnectionPool(self.url, min_size=1, max_size=8, open=True,
                                                         kwargs={"connect_timeout": 2}, name=str(self),
                                                         check=psycopg_pool.ConnectionPool.check_connection,
                                                         reconnect_timeout=3600.0)
            return self._pool

    def close(self) -> None:
        """PostgreSQL's pool closed (nothing to do for SQLite, whose connections close after each use)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def columns(self, db: Any, table: str) -> set[str]:
        """A table's columns (for the stores' migrations)."""
        if self.url:
            rows = db.execute("SELECT column_name FROM information_schema.columns WHERE table_name = ?", (table,))
            return {r[0] for r in rows}
        return {r[1] for r in db.execute(f"PRAGMA table_info({table})")}

    def lock(self, db: Any, name: str) -> None:
        """On PostgreSQL, serialise this transaction with every replica's that takes the same lock (a booking's
        overlap check, the schema at start); SQLite's writers are serialised already."""
        if self.url:
            db.execute("SELECT pg_advisory_xact_lock(hashtext(?))", (name,))


def database(target: Database | Path | str) -> Database:
    return target if isinstance(target, Database) else Database(target)
