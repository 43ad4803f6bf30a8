"""Who is asking: the instructor, a student of a class, or anyone (a twin needs no login).

The instructor's key is set by the server's owner (``GANTRY_INSTRUCTOR_KEY``) or made at the first start and
printed once; only its scrypt hash is kept, in the data directory's database. Students join with a class code
the instructor made and a name, and get a token of 192 random bits; only its SHA-256 is kept (a random token
needs no slow hash: nothing can be guessed from it). Both go as ``Authorization: Bearer ...``.

The seam for a university login (OIDC, or LTI 1.3 from the learning platform) is ``People.principal``: a
request that carries the platform's identity becomes a ``Principal`` there, and nothing else changes.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from ..clock import REAL, Clock
from ..store.db import Database, database
from ..store.people import PeopleRecords
from .limits import SOURCE, Buckets, TooManyError

SCRYPT = {"n": 2**14, "r": 8, "p": 1, "dklen": 32}  # OpenSSL's scrypt, about 50 ms a check: once per key (cached)
# an unknown token is checked (scrypt) at most this often per source, beyond it refused unchecked: a flood of
# guesses costs its own source alone, and the instructor's key from anywhere else is checked at once
SCRYPT_PER_SOURCE_S, SCRYPT_SOURCE_BURST = 1.0, 3
SCRYPT_PER_S = 10  # and all sources together that have been guessing lately (a fresh source is always checked)
CODE_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"  # no 0/O, 1/I: read out in a lab
CODE_LENGTH = 12  # 60 bits, shown as three groups of four (ABCD-EFGH-JKLM)
JOIN_MISSES_PER_S, JOIN_MISS_BURST = 0.2, 10  # wrong class codes per source: 10 at once, then one each 5 s


@dataclass(frozen=True)
class Principal:
    kind: Literal["instructor", "student", "anyone"]
    id: str = ""
    name: str = ""

    @property
    def owner(self) -> str:
        """What a session or a notebook records as its owner."""
        return f"{self.kind}:{self.id}" if self.kind != "anyone" else ""


ANYONE = Principal("anyone")
INSTRUCTOR = Principal("instructor", "instructor", "instructor")


def canonical(code: str) -> str:
    """A class code as typed (any case, with or without the dashes and spaces) as it is kept."""
    return "".join(code.split()).replace("-", "").upper()


def grouped(code: str) -> str:
    """A kept code as shown: groups of four (a code from before CODE_LENGTH, of 8, stays as it was)."""
    return "-".join(code[i : i + 4] for i in range(0, len(code), 4)) if len(code) == CODE_LENGTH else code


def _sha(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8", "surrogateescape")).hexdigest()


class People:
    def __init__(self, db_path: Path | Database, instructor_key: str | None = None, clock: Clock = REAL) -> None:
        self.clock = clock
        self.db = database(db_path)
        self._scrypt = threading.Lock()
        self._per_source = Buckets(SCRYPT_PER_SOURCE_S, SCRYPT_SOURCE_BURST, clock)
        self._all = Buckets(SCRYPT_PER_S, SCRYPT_PER_S, clock)
        self._misses = Buckets(JOIN_MISSES_PER_S, JOIN_MISS_BURST, clock)
        self._wrong: dict[str, None] = {}  # the latest wrong guesses (insertion-ordered): not checked again
        self._known_keys: set[str] = set()  # SHA-256 of keys that passed scrypt once: no 50 ms per request
        self._students: dict[str, Principal] = {}  # SHA-256 of students' tokens seen: no query per request
        self.records = PeopleRecords(self.db)
        self.new_key = self._ensure_instructor(instructor_key)

    def _ensure_instructor(self, key: str | None) -> str | None:
        """The owner's key replaces any stored one; with none, a key is made once and returned (to print)."""
        made: list[str] = []

        def salted(stored: bool) -> tuple[bytes, bytes] | None:
            if key is None and stored:
                return None
            new = key or secrets.token_urlsafe(24)
            if key is None:
                made.append(new)
            salt = secrets.token_bytes(16)
            return salt, hashlib.scrypt(new.encode(), salt=salt, **SCRYPT)

        self.records.replace_instructor(salted, self.clock.wall())
        return made[0] if made else None

    def is_instructor(self, token: str) -> bool:
        sha = _sha(token)
        if sha in self._known_keys:
            return True
        row = self.records.instructor()
        if row is None or len(token) > 512 or sha in self._wrong:
            return False
        source = SOURCE.get()
        fresh = self._per_source.full(source)  # no guess from here lately: checked whatever others do
        if self._per_source.take(source) or (not fresh and self._all.take("")):
            return False  # a flood of guesses from here: refused unchecked, and it cannot fill the workers
        with self._scrypt:  # one at a time: wrong tokens sent in a flood cost one core at most, in threads
            ok = hmac.compare_digest(hashlib.scrypt(token.encode("utf-8", "surrogateescape"), salt=row[0], **SCRYPT),
                                     row[1])
        if ok:
            self._known_keys.add(sha)
        else:
            self._wrong[sha] = None
            while len(self._wrong) > 4096:
                self._wrong.pop(next(iter(self._wrong)))
        return ok

    def new_class(self) -> str:
        """A class code: CODE_LENGTH symbols (60 bits; joining is rate-limited per source), in groups of four."""
        code = "".join(secrets.choice(CODE_ALPHABET) for _ in range(CODE_LENGTH))
        self.records.add_class(code, self.clock.wall())
        return grouped(code)

    def classes(self) -> list[str]:
        return [grouped(c) for c in self.records.classes()]

    def join(self, code: str, name: str) -> tuple[str, str] | None:
        """A new student of the class: (token, student_id), or None if there is no such class. A source that
        missed too often lately (a guesser: 108 guesses a second once) gets TooManyError, right code or not."""
        code, source = canonical(code), SOURCE.get()
        wait = self._misses.wait_s(source)
        if wait:
            raise TooManyError(f"too many wrong class codes from here: try again in {wait:.0f} s (check the code with "
                          "your instructor)", wait)
        token, sid = secrets.token_urlsafe(24), uuid.uuid4().hex[:12]
        if self.records.add_student(code, lambda: (sid, name.strip(), _sha(token)), self.clock.wall()) is None:
            self._misses.take(source)
            return None
        return token, sid

    def student(self, token: str) -> Principal | None:
        sha = _sha(token)
        if sha in self._students:
            return self._students[sha]
        row = self.records.student(sha)
        if row is None:
            return None
        who = self._students[sha] = Principal("student", row[0], row[1])
        while len(self._students) > 10_000:
            self._students.pop(next(iter(self._students)))
        return who

    def screen(self, authorization: str | None) -> tuple[bool, Principal | None]:
        """(decided, who) without the database or a thread (on the event loop): a bearer seen before is known at
        once; an unknown one from a source that has spent its key checks (a flood) is refused at once, so that
        its flood never queues in the workers ahead of anyone else's request. Else (False, None): ask
        ``principal``. (A student's token first used from a flooding source waits for the flood to stop.)"""
        if not authorization or not authorization.lower().startswith("bearer "):
            return False, None
        sha = _sha(authorization[7:].strip())
        if sha in self._known_keys:
            return True, INSTRUCTOR
        if sha in self._students:
            return True, self._students[sha]
        if sha in self._wrong or self._per_source.wait_s(SOURCE.get()):
            return True, None
        return False, None

    def name_of(self, owner: str) -> str:
        """A session's or notebook's owner as people call them ("" for anyone)."""
        kind, _, sid = owner.partition(":")
        if kind == "instructor":
            return "instructor"
        if kind != "student":
            return ""
        name = self.records.name(sid)
        return name if name is not None else sid

    def classmates(self, owner: str, name: str) -> list[tuple[str, str]]:
        """(id, name) of each student of the owner's class who joined with this name (case aside), the owner
        left out: a lab partner is added by name from the class roster."""
        kind, _, sid = owner.partition(":")
        if kind != "student":
            return []
        return self.records.classmates(sid, name.strip().lower())

    def principal(self, authorization: str | None) -> Principal | None:
        """The bearer's identity; ANYONE without a header; None for a token nobody issued. Blocking (a first
        instructor check is a 50 ms scrypt): call it in a thread."""
        if not authorization:
            return ANYONE
        if not authorization.lower().startswith("bearer "):
            return None
        token = authorization[7:].strip()
        return self.student(token) or (INSTRUCTOR if self.is_instructor(token) else None)
