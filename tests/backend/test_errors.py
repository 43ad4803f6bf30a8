"""The domain's errors (backend/errors.py) and the one table that maps them to HTTP (backend/web/errors.py)."""

from __future__ import annotations

import asyncio

import httpx
import pytest
from fastapi import FastAPI, HTTPException

from backend.errors import (
    Forbidden,
    Invalid,
    LabError,
    NotFound,
    NotSignedIn,
    SessionStateError,
    Unreachable,
    unprocessable,
)
from backend.web import errors as web_errors

CASES = [
    (Invalid("steps.0", "a step needs a time"), 422,
     [{"loc": ["body", "steps", "0"], "msg": "a step needs a time", "type": "value_error"}], {}),
    (SessionStateError("the rig is in use"), 409, "the rig is in use", {}),
    (NotFound("no session 'x'"), 404, "no session 'x'", {}),
    (NotSignedIn("join the class first", headers={"WWW-Authenticate": "Bearer"}), 401, "join the class first",
     {"www-authenticate": "Bearer"}),
    (Forbidden("another student's"), 403, "another student's", {}),
    (Unreachable("the broker does not answer", headers={"Retry-After": "1"}), 503, "the broker does not answer",
     {"retry-after": "1"}),
    (LabError("the rig said 500"), 500, "the rig said 500", {}),
]


@pytest.mark.parametrize(("exc", "status", "detail", "headers"), CASES,
                         ids=["invalid", "state", "not-found", "not-signed-in", "forbidden", "unreachable", "other"])
def test_each_domain_error_reaches_the_user_with_its_status_body_and_headers(exc, status, detail, headers):
    app = FastAPI()
    web_errors.install(app)

    @app.get("/raise")
    def _raise() -> None:
        raise exc

    async def ask() -> httpx.Response:
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://test") as client:
            return await client.get("/raise")

    r = asyncio.run(ask())
    assert r.status_code == status and r.json() == {"detail": detail}
    assert {k: r.headers.get(k) for k in headers} == headers
    assert web_errors.status_of(exc) == status


def test_every_kind_of_domain_error_has_a_status_and_a_router_raises_the_same_answer():
    kinds = {Invalid, SessionStateError, NotFound, NotSignedIn, Forbidden, Unreachable, LabError}
    assert set(web_errors.STATUS) == kinds
    as_http = web_errors.unprocessable("K", "gains must be finite")
    assert isinstance(as_http, HTTPException) and as_http.status_code == 422
    assert as_http.detail == unprocessable("K", "gains must be finite").detail
    assert str(unprocessable("K", "gains must be finite")) == str(as_http.detail)
