"""Who is asking, as the routers need it: the lab of the app, the bearer (or the page's cookie) as a person,
the operator of a session, the instructor. 401 without a known token, 403 with the wrong one."""

from __future__ import annotations

import asyncio

from fastapi import HTTPException, Request

from ..lab.lab import Lab
from ..lab.people import ANYONE, Principal
from ..lab.session import Session

__all__ = ["COOKIE", "client_of", "instructor", "lab_of", "operator", "person", "principal"]


def lab_of(request: Request) -> Lab:
    return request.app.state.lab


async def operator(session: Session, authorization: str | None, lab: Lab | None = None) -> str:
    """401 without a bearer token, 403 with the wrong one: one operator per rig. The session's token, or its
    student's own token, or the instructor's key (who may stop, reset or end any session): which of them
    ("operator", "student" or "instructor")."""
    if not authorization or not authorization.lower().startswith("bearer "):
        raise HTTPException(401, detail="this needs the operator's token: Authorization: Bearer <operator_token>",
                            headers={"WWW-Authenticate": "Bearer"})
    token = authorization[7:].strip()
    if session.token_ok(token):
        session.operated = True
        return "operator"
    who = await principal(lab, authorization) if lab is not None else None
    if who is None or not (who.kind == "instructor" or (who.kind == "student" and who.owner == session.owner)):
        raise HTTPException(403, detail="only the session's operator may do this; observers can watch the stream")
    return who.kind


async def principal(lab: Lab, authorization: str) -> Principal | None:
    """The bearer as a person: a known one (or a flood's guess) at once, else checked in a thread."""
    decided, who = lab.people.screen(authorization)
    return who if decided else await asyncio.to_thread(lab.people.principal, authorization)


COOKIE = "gantry_person"  # the page's sign-in: HttpOnly, SameSite=Strict (and the guard's same-origin rule)


async def person(lab: Lab, authorization: str | None, request: Request | None = None) -> Principal:
    """The bearer (or the page's cookie) as a person (the instructor, a student, or anyone); 401 for a token
    nobody issued."""
    cookie = request.cookies.get(COOKIE) if request is not None and not authorization else None
    if cookie:
        authorization = f"Bearer {cookie}"
    who = await principal(lab, authorization) if authorization else ANYONE
    if who is None:
        raise HTTPException(401, detail="unknown token: join the class (POST /api/auth/join with the class code and "
                                        "your name) and send Authorization: Bearer <token>",
                            headers={"WWW-Authenticate": "Bearer"})
    return who


def client_of(request: Request) -> str:
    return request.client.host if request.client else "?"


async def instructor(lab: Lab, authorization: str | None) -> Principal:
    who = await person(lab, authorization)
    if who.kind != "instructor":
        raise HTTPException(403, detail="only the instructor may do this (Authorization: Bearer <instructor key>)")
    return who
