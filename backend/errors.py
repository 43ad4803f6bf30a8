"""The domain's refusals: each kind of error the lab, its queues and its runs raise, with no HTTP in them.

``backend/web/errors.py`` maps each kind to its status code, in one table (``STATUS``); ``detail`` is what
the answer's body says, in FastAPI's shape (a 422's is a list of {loc, msg, type} naming the field).
"""

# ruff: noqa: N818 - refusals are named for what they say (the house's NotYours, Refused), not "...Error"
from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from gantry_core import GantryError

__all__ = ["Forbidden", "Invalid", "LabError", "NotFound", "NotSignedIn", "SessionStateError", "Unreachable",
           "field_errors", "finite", "unprocessable"]


class LabError(Exception):
    """A refusal of the domain: ``detail`` for the answer's body, ``headers`` for the answer's headers."""

    def __init__(self, detail: Any, headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.detail, self.headers = detail, headers

    def __str__(self) -> str:
        return self.detail if isinstance(self.detail, str) else str(self.detail)


class SessionStateError(LabError):
    """A command that the session's (or the queue's) current state does not allow (HTTP 409)."""


class Invalid(LabError):
    """Input the lab will not take, naming its field (HTTP 422)."""

    def __init__(self, field: str, message: str) -> None:
        loc: list[str] = ["body", *field.split(".")] if field else ["body"]
        super().__init__([{"loc": loc, "msg": message, "type": "value_error"}])
        self.field, self.message = field, message


class NotFound(LabError):
    """No such session, run or ticket (HTTP 404)."""


class NotSignedIn(LabError):
    """This needs a signed-in person (HTTP 401)."""


class Forbidden(LabError):
    """Signed in, but not theirs to do (HTTP 403)."""


class Unreachable(LabError):
    """A part of the lab that does not answer just now: the broker, a rig offline (HTTP 503)."""


def unprocessable(field: str, message: str) -> Invalid:
    """The refusal of a field's value (a 422 in FastAPI's own shape)."""
    return Invalid(field, message)


@contextmanager
def field_errors(field: str) -> Iterator[None]:
    """Turn a gantry_core error into a refusal that names the request field it came from."""
    try:
        yield
    except GantryError as exc:
        raise unprocessable(field, str(exc)) from None


def finite(value: Any) -> Any:
    """NaN and infinity have no JSON form: send null (the metric's reason says why)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value
