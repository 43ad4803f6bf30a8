"""People: the instructor makes class codes; a student joins with one and a name, and gets a personal token."""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, Header, HTTPException, Request, Response

from ...schemas.common import ErrorOut
from ...schemas.people import JoinIn
from ..auth import COOKIE, instructor, lab_of, person

router = APIRouter(prefix="/api", tags=["people"], responses={
    401: {"model": ErrorOut, "description": "no token, or one nobody issued"},
    403: {"model": ErrorOut, "description": "the instructor's only"},
    404: {"model": ErrorOut, "description": "no class with that code"},
    429: {"model": ErrorOut, "description": "too many wrong class codes from this address lately (Retry-After)"},
})


@router.post("/classes", status_code=201)
async def new_class(request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, str]:
    """A class code for students to join with (instructor)."""
    lab = lab_of(request)
    await instructor(lab, authorization)
    return {"code": await asyncio.to_thread(lab.people.new_class)}


@router.get("/classes")
async def classes(request: Request, authorization: Annotated[str | None, Header()] = None) -> list[str]:
    """Every class code made so far (instructor)."""
    lab = lab_of(request)
    await instructor(lab, authorization)
    return await asyncio.to_thread(lab.people.classes)


@router.post("/auth/join")
async def join(body: JoinIn, request: Request, response: Response) -> dict[str, str]:
    """Join a class: a personal token (keep it: it is shown once) for ``Authorization: Bearer``; the page
    gets it as an HttpOnly, SameSite=Strict cookie too."""
    got = await asyncio.to_thread(lab_of(request).people.join, body.code, body.name)
    if got is None:
        raise HTTPException(404, detail=f"no class with the code {body.code!r}: check it with your instructor")
    response.set_cookie(COOKIE, got[0], httponly=True, samesite="strict", path="/", max_age=180 * 24 * 3600,
                        secure=request.url.scheme == "https")
    return {"token": got[0], "student_id": got[1]}


@router.post("/auth/leave")
def leave(response: Response) -> dict[str, str]:
    """Sign this browser out (the cookie goes; the token still works for scripts that hold it)."""
    response.delete_cookie(COOKIE, path="/")
    return {"status": "signed out"}


@router.get("/auth/me")
async def me(request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Who the server takes the bearer to be."""
    who = await person(lab_of(request), authorization, request)
    return {"kind": who.kind, "id": who.id or None, "name": who.name or None}
