"""Runs: experiments the server carries out on a session (operator only), read by whoever may read its session's
data (backend/lab/access.py)."""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, Body, Header, HTTPException, Path, Query, Request

from ...schemas.common import ErrorOut
from ...schemas.runs import RunCreated, RunIn, RunOut
from ..auth import lab_of, operator
from .recordings import may_read_session, owners, refuse, viewer

router = APIRouter(tags=["runs"], responses={
    401: {"model": ErrorOut, "description": "no operator token (or, to read, a signed-in student's run asked without "
                                            "signing in)"},
    403: {"model": ErrorOut, "description": "not the session's operator, or another student's run"},
    404: {"model": ErrorOut, "description": "no such session or run"},
    409: {"model": ErrorOut, "description": "a run is in progress on the session, or the session cannot run one"},
})
Id = Annotated[str, Path(min_length=1, max_length=40)]


@router.post("/api/sessions/{sid}/runs", status_code=202, response_model=RunCreated)
async def start_run(sid: Id, request: Request, body: Annotated[RunIn, Body()],
                    authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Start a run from a plan (free_swing, sine_test, bode_sweep, tap_response, step_response, shaped_move, centre,
    commission).

    One run at a time per session: a second is 409, not queued. The stream carries
    ``{"type": "run", "id", "state", "progress", "step"}``; ``GET /api/runs/{id}`` has the result.
    The operator's heartbeats must go on while it runs, as for any driven motor.
    """
    lab = lab_of(request)
    s = lab.get(sid)
    await operator(s, authorization, lab)
    nb = await asyncio.to_thread(lab.runs.store.notebook, body.notebook_id) if body.notebook_id else None
    if nb is not None and nb.get("owner"):  # a student's notebook: only they (their token or cookie) write in it
        from .notebooks import may_use

        try:  # the bearer may be their own token; an operator token says nothing of a person: then the cookie
            await may_use(request, nb, authorization)
        except HTTPException as exc:
            if exc.status_code != 401:
                raise
            await may_use(request, nb, None)
    run = await lab.runs.start(s, body)
    return {"id": run["id"], "state": run["state"]}


@router.get("/api/runs/{rid}", response_model=RunOut)
async def get_run(rid: Id, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """A run: its plan, state, progress, exact times (session clock), prediction, result and recording. A signed-in
    student's is theirs and the instructor's (and its notebook's readers')."""
    run = await lab_of(request).runs.get(rid)
    v = await viewer(request, authorization)
    if not v.may_read(run["session_id"], (await owners(request, [run["session_id"]])).get(run["session_id"])):
        nb = await asyncio.to_thread(lab_of(request).runs.store.notebook, run["notebook_id"]) \
            if run.get("notebook_id") else None
        if nb is None or (nb.get("owner") and v.who.owner != nb["owner"]):  # a notebook one may read shows it
            refuse(v, f"run {rid}")
    return run


@router.get("/api/runs", response_model=list[RunOut])
async def list_runs(request: Request, session_id: Annotated[str | None, Query(max_length=40)] = None,
                    notebook_id: Annotated[str | None, Query(max_length=40)] = None,
                    authorization: Annotated[str | None, Header()] = None) -> list[dict[str, Any]]:
    """Runs, oldest first: one notebook's (by the notebook's rule), one session's (by its owner's), or, without
    either, one's own (the instructor's: every run)."""
    lab = lab_of(request)
    v = await viewer(request, authorization)
    if notebook_id:
        nb = await asyncio.to_thread(lab.runs.store.notebook, notebook_id)
        if nb is not None:
            from .notebooks import may_use

            await may_use(request, nb, None if v.sessions else authorization)
    if session_id and not notebook_id:
        await may_read_session(request, v, session_id, f"session {session_id}")
    runs = await lab.runs.list(session_id, notebook_id)
    if session_id or notebook_id:
        return runs
    who = await owners(request, [r["session_id"] for r in runs])
    return [r for r in runs if v.lists(r["session_id"], who.get(r["session_id"]))]


@router.delete("/api/runs/{rid}", response_model=RunOut)
async def abort_run(rid: Id, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Abort (the session's operator): motor off, state 'interrupted', nothing measured from the partial window."""
    lab = lab_of(request)
    sid = lab.runs.session_of(rid)
    if sid is None:
        return await lab.runs.abort(rid)  # 404, or 409: finished already
    s = lab.sessions.get(sid)
    if s is None:
        raise HTTPException(404, detail=f"the session of run {rid} is gone")
    await operator(s, authorization, lab)
    return await lab.runs.abort(rid)


@router.get("/api/rig/commissioning")
async def rig_commissioning(request: Request) -> dict[str, Any]:
    """The server's board: whether it must pass commissioning (a Quanser board does; the twin does not), and
    its last commissioning run's checks (each passed or failed, with the sentence that says what to fix)."""
    lab = lab_of(request)
    board = lab.settings.backend == "quanser"
    last = await lab.runs.latest_commission(lab.board) if board else None
    return {"board": lab.board if board else None, "required": board,
            "passed": bool(last["result"]["passed"]) if last else (None if board else True),
            "run_id": last["id"] if last else None, "checks": last["result"]["checks"] if last else []}
