"""The instructor's key hash, the classes and their students, as rows (``lab/people.py`` is what they mean)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from .db import Database

Salted = tuple[bytes, bytes]  # (salt, scrypt hash) of the instructor's key


class PeopleRecords:
    def __init__(self, db: Database) -> None:
        self.db = db
        self._lock = threading.Lock()
        with self.db.connect() as con:
            self.db.lock(con, "schema")
            con.execute("CREATE TABLE IF NOT EXISTS instructor (salt BLOB, hash BLOB, created_at REAL)")
            con.execute("CREATE TABLE IF NOT EXISTS classes (code TEXT PRIMARY KEY, created_at REAL)")
            con.execute("CREATE TABLE IF NOT EXISTS students (id TEXT PRIMARY KEY, name TEXT, class_code TEXT, "
                        "token_sha TEXT UNIQUE, created_at REAL)")

    def replace_instructor(self, salted: Callable[[bool], Salted | None], wall: float) -> None:
        """In one transaction (two replicas starting at once on one PostgreSQL make one key, not two):
        ``salted(stored)`` says the new key's (salt, hash), or None to keep the stored one."""
        with self._lock, self.db.connect() as con:
            self.db.lock(con, "instructor")
            stored = con.execute("SELECT salt FROM instructor").fetchone() is not None
            new = salted(stored)
            if new is None:
                return
            con.execute("DELETE FROM instructor")
            con.execute("INSERT INTO instructor VALUES (?, ?, ?)", (*new, wall))

    def instructor(self) -> Salted | None:
        with self.db.connect() as con:
            row = con.execute("SELECT salt, hash FROM instructor").fetchone()
        return (row[0], row[1]) if row is not None else None

    def add_class(self, code: str, wall: float) -> None:
        with self._lock, self.db.connect() as con:
            con.execute("INSERT INTO classes VALUES (?, ?)", (code, wall))

    def classes(self) -> list[str]:
        with self.db.connect() as con:
            return [r[0] for r in con.execute("SELECT code FROM classes ORDER BY created_at")]

    def add_student(self, code: str, new: Callable[[], tuple[str, str, str]], wall: float) -> tuple[str, str] | None:
        """A student of the class (``new()`` gives their id, name and token's SHA-256): (id, name), or None if
        there is no such class."""
        with self._lock, self.db.connect() as con:
            if con.execute("SELECT 1 FROM classes WHERE code = ?", (code,)).fetchone() is None:
                return None
            sid, name, sha = new()
            con.execute("INSERT INTO students VALUES (?, ?, ?, ?, ?)", (sid, name, code, sha, wall))
        return sid, name

    def student(self, token_sha: str) -> tuple[str, str] | None:
        """(id, name) of the student whose token has this SHA-256."""
        with self.db.connect() as con:
            row = con.execute("SELECT id, name FROM students WHERE token_sha = ?", (token_sha,)).fetchone()
        return (row[0], row[1]) if row is not None else None

    def name(self, sid: str) -> str | None:
        with self.db.connect() as con:
            row = con.execute("SELECT name FROM students WHERE id = ?", (sid,)).fetchone()
        return str(row[0]) if row else None

    def classmates(self, sid: str, lower_name: str) -> list[tuple[str, str]]:
        """(id, name) of each student of sid's class with this name (case aside), sid left out."""
        with self.db.connect() as con:
            row = con.execute("SELECT class_code FROM students WHERE id = ?", (sid,)).fetchone()
            if row is None:
                return []
            rows: Any = con.execute("SELECT id, name FROM students WHERE class_code = ? AND id <> ? AND lower(name) = ? "
                                    "ORDER BY created_at", (row[0], sid, lower_name)).fetchall()
        return [(str(r[0]), str(r[1])) for r in rows]
