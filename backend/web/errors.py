"""How errors reach the user, in one place: each domain error's status code (``STATUS``), bad input as 422
naming the field, state errors as 409, and the handlers that say so."""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from contextlib import contextmanager

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from gantry_core import GantryError

from ..errors import Forbidden, Invalid, LabError, NotFound, NotSignedIn, SessionStateError, Unreachable
from ..errors import field_errors as domain_field_errors
from ..lab.limits import TooManyError

log = logging.getLogger("gantry.errors")

# the one table: a domain error's status code (the first of its classes found here, most derived first)
STATUS: dict[type[LabError], int] = {
    Invalid: 422,
    SessionStateError: 409,
    NotFound: 404,
    NotSignedIn: 401,
    Forbidden: 403,
    Unreachable: 503,
    LabError: 500,
}


def status_of(exc: LabError) -> int:
    return next(STATUS[k] for k in type(exc).__mro__ if k in STATUS)


def http(exc: LabError) -> HTTPException:
    """The domain error as the HTTPException a router raises (the same status, body and headers)."""
    return HTTPException(status_of(exc), detail=exc.detail, headers=exc.headers)


def unprocessable(field: str, message: str) -> HTTPException:
    """A 422 in FastAPI's own shape: ``detail`` is a list of {loc, msg, type}."""
    return http(Invalid(field, message))


@contextmanager
def field_errors(field: str) -> Iterator[None]:
    """Turn a gantry_core error into a 422 that names the request field it came from."""
    try:
        with domain_field_errors(field):
            yield
    except Invalid as exc:
        raise http(exc) from None


def install(app: FastAPI) -> None:
    @app.exception_handler(LabError)
    async def _domain(_: Request, exc: LabError) -> JSONResponse:
        return JSONResponse({"detail": exc.detail}, status_code=status_of(exc), headers=exc.headers)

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

    from ..store.db import Unavailable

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


__all__ = ["STATUS", "field_errors", "http", "install", "status_of", "unprocessable"]
