"""Recordings: labelled windows of a session's samples, as JSON, CSV or MATLAB files.

A signed-in student's are theirs and the instructor's (backend/lab/access.py); anonymous practice's are open to
whoever holds their ids. A list asked for without a session is one's own."""

from __future__ import annotations

import asyncio
import json
from typing import Annotated, Any, Literal, NoReturn

from fastapi import APIRouter, Header, HTTPException, Path, Query, Request
from fastapi.responses import Response

from ...lab.access import Viewer
from ...runs.export import file_name, to_csv, to_mat
from ...schemas.common import ErrorOut
from ..auth import lab_of, person

router = APIRouter(prefix="/api/recordings", tags=["recordings"], responses={
    401: {"model": ErrorOut, "description": "a signed-in student's, asked without signing in"},
    403: {"model": ErrorOut, "description": "another student's"},
    404: {"model": ErrorOut, "description": "no such recording"}})


async def viewer(request: Request, authorization: str | None) -> Viewer:
    """Who reads: the person (bearer, or the page's cookie), and the sessions whose operator token the bearer is
    (an operator token says nothing of a person: then the cookie, if any, says who)."""
    lab = lab_of(request)
    token = authorization[7:].strip() if authorization and authorization.lower().startswith("bearer ") else ""
    held = frozenset(s.id for s in list(lab.sessions.values()) if token and s.token_ok(token))
    return Viewer(await person(lab, None if held else authorization, request), held)


async def owners(request: Request, session_ids: list[str] | None) -> dict[str, str]:
    """session id -> owner: the record kept with the runs, and the sessions this server has open."""
    lab = lab_of(request)
    got = await asyncio.to_thread(lab.runs.store.owners, session_ids)
    for s in list(lab.sessions.values()):
        if session_ids is None or s.id in session_ids:
            got.setdefault(s.id, s.owner)
    return got


def refuse(v: Viewer, what: str) -> NoReturn:
    if v.who.kind == "anyone":
        raise HTTPException(401, detail=f"{what} is a signed-in student's: sign in as them (join the class on the "
                                        "page) or send their token, or the session's operator token",
                            headers={"WWW-Authenticate": "Bearer"})
    raise HTTPException(403, detail=f"{what} is another student's")


async def may_read_session(request: Request, v: Viewer, sid: str, what: str) -> None:
    if not v.may_read(sid, (await owners(request, [sid])).get(sid)):
        refuse(v, what)


@router.get("")
async def list_recordings(request: Request, session_id: Annotated[str | None, Query(max_length=64)] = None,
                          authorization: Annotated[str | None, Header()] = None) -> list[dict[str, Any]]:
    """One session's recordings, oldest first; without a session, one's own (the instructor's: every one)."""
    storage = lab_of(request).storage
    assert storage is not None
    v = await viewer(request, authorization)
    if session_id:
        await may_read_session(request, v, session_id, f"session {session_id}")
    await asyncio.to_thread(storage.settle)  # a recording stopped a moment ago is listed with its end
    if session_id:
        return await asyncio.to_thread(storage.recordings, session_id)
    recs = await asyncio.to_thread(storage.recordings, None)
    who = await owners(request, [r["session_id"] for r in recs])
    return [r for r in recs if v.lists(r["session_id"], who.get(r["session_id"]))]


@router.get("/{rid}")
async def get_recording(rid: Annotated[str, Path(max_length=64)], request: Request,
                        format: Literal["json", "csv", "mat"] = "json",
                        authorization: Annotated[str | None, Header()] = None) -> Response:
    """The samples at the full loop rate: t (s), x_c (m), alpha (rad), v (V)."""
    storage = lab_of(request).storage
    assert storage is not None
    await asyncio.to_thread(storage.settle)  # one stopped a moment ago: whole, its last rows included
    rec = await asyncio.to_thread(storage.recording, rid)
    if rec is None:
        raise HTTPException(404, detail=f"no recording {rid}")
    await may_read_session(request, await viewer(request, authorization), rec["session_id"], f"recording {rid}")
    data = await asyncio.to_thread(storage.recording_samples, rec)
    name = file_name(rec)
    if format == "csv":
        return Response(to_csv(rec, data), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="{name}.csv"'})
    if format == "mat":
        return Response(to_mat(rec, data), media_type="application/x-matlab-data",
                        headers={"Content-Disposition": f'attachment; filename="{name}.mat"'})
    body = rec | {"t_s": data[:, 0].tolist(), "x_m": data[:, 1].tolist(), "alpha_rad": data[:, 2].tolist(),
                  "v": data[:, 3].tolist()}
    return Response(json.dumps(body), media_type="application/json")
