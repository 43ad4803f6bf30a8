"""How errors reach the user: domain errors as 422 naming the field, state errors as 409."""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from gantry_core import GantryError

from .lab.limits import TooManyError

log = logging.getLogger("gantry.errors")


class SessionStateError(Exception):
    """A command that the session's current state does not allow (HTTP 409)."""


def unprocessable(field: str, message: str) -> HTTPException:
    """A 422 in FastAPI's own shape: ``detail`` is a list of {loc, msg, type}."""
    loc: list[str] = ["body", *field.split(".")] if field else ["body"]
    return HTTPException(422, detail=[{"loc": loc, "msg": message, "type": "value_error"}])


@contextmanager
def field_errors(field: str) -> Iterator[None]:
    """Turn a gantry_core error into a 422 that names the request field it came from."""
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


def install(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own shape, less the echoed input: a NaN or infinity there has no JSON form
        # and would turn a 422 into a 500.
        detail = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
                  for e in exc.errors()]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(GantryError)
    async def _gantry(_: Request, exc: GantryError) -> JSONResponse:
        return JSONResponse({"detail": [{"loc": ["body"], "msg": str(exc), "type": "value_error"}]}, status_code=422)

    @app.exception_handler(ArithmeticError)
    async def _numbers(_: Request, exc: ArithmeticError) -> JSONResponse:
        # a safety net: inputs at the edge of the float range (5e-324, 1e308) that a bound let through
        log.warning("arithmetic error on a request: %r", exc)
        return JSONResponse({"detail": [{"loc": ["body"], "msg": f"the numbers given lead out of range ({exc}); "
                                         "use values of a physical size", "type": "value_error"}]}, status_code=422)

    from .store.db import Unavailable

    for kind in Unavailable:  # PostgreSQL down or restarting: try again in a moment (never a 500, never a hang)
        @app.exception_handler(kind)
        async def _unavailable(_: Request, exc: Exception) -> JSONResponse:
            log.warning("the database does not answer: %s", exc)
            return JSONResponse({"detail": "the lab's database does not answer just now: try again in a moment "
                                           "(what needs no database, the twin and the streams, goes on)"},
                                status_code=503, headers={"Retry-After": "1"})

    @app.exception_handler(TooManyError)
    async def _too_many(_: Request, exc: TooManyError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=429,
                            headers={"Retry-After": str(max(1, math.ceil(exc.retry_after_s)))})

    @app.exception_handler(SessionStateError)
    async def _state(_: Request, exc: SessionStateError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=409)
