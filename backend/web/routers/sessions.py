"""Live sessions: create, watch (websocket), command (operator only), close."""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Annotated, Any

from fastapi import APIRouter, Body, Header, HTTPException, Request, WebSocket, WebSocketDisconnect
from starlette.websockets import WebSocketState

from ...clock import REAL
from ...errors import LabError, SessionStateError
from ...lab.lab import Lab
from ...lab.session import Session
from ...schemas.common import ErrorOut, resolve
from ...schemas.sessions import Command, SessionIn
from ..auth import COOKIE, client_of, lab_of, operator, person
from ..errors import field_errors, unprocessable

router = APIRouter(prefix="/api/sessions", tags=["sessions"], responses={
    401: {"model": ErrorOut, "description": "no operator token"},
    404: {"model": ErrorOut, "description": "no such session"},
    409: {"model": ErrorOut, "description": "not allowed in the session's state, or no slot free"},
})
AUTH_WAIT_S = 5.0


def tell(s: Session, detail: str) -> None:
    """A notice on the session's stream for its student's page (who stopped or ended it, and why)."""
    s.hub.publish_threadsafe({"type": "notice", "detail": detail})


@router.post("", status_code=201)
async def create(request: Request, body: Annotated[SessionIn | None, Body()] = None,
                 authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Start a session on the twin ("sim") or the server's Quanser board (default: the server's backend);
    you are its operator. Anyone may practise on the twin; the board is for a student of the class (their
    token from ``POST /api/auth/join``) or the instructor, one at a time: while it is in use, 409 and the way
    to its queue.

    On a twin, ``model.pendulum`` and ``model.cart_weight`` choose the rig's physical make-up; model
    overrides are for predictions and designs only and never reach the rig or its safety envelope.
    """
    body = body or SessionIn()
    with field_errors("model"):
        _, params = resolve(body.model)
    if params is None:
        raise unprocessable("model", "a session runs the physical rig: give pendulum/cart_weight/overrides, not A and B")
    sel = body.model
    lab = lab_of(request)
    backend = body.backend or lab.settings.backend  # on a board's server, {} is the board, not a twin
    who = await person(lab, authorization, request)
    pendulum = (sel.pendulum if sel else None) or "long"
    kind = body.kind or (lab.settings.board_kind if backend == "quanser" else "ip02_spg")
    # the SIP's cart carries no weight (the courseware's NO_LOAD), the gantry's does, unless the model says
    cart_weight = kind != "ip02_sip" if sel is None or sel.cart_weight is None else sel.cart_weight
    if backend == "quanser" and kind != lab.settings.board_kind:
        raise unprocessable("kind", f"this server's board carries the {lab.settings.board_kind} (GANTRY_BOARD_KIND), "
                                    f"not the {kind}: ask for that kind, or a twin (backend 'sim')")
    if backend == "quanser" and body.alpha0_deg is not None:
        raise unprocessable("alpha0_deg", "on a board the pendulum is brought up by hand: alpha0_deg is the twin's")
    if kind == "ip02_sip" and body.rig is not None:
        raise unprocessable("kind", "the inverted pendulum (kind 'ip02_sip') runs on this server's twin or board; "
                                    "on an agent's rig it is not offered yet")
    if body.rig is not None:  # an agent's rig (the broker's): anyone on a twin, a student or the instructor on a board
        reg = await asyncio.to_thread(lab.broker.rig, body.rig) if lab.broker is not None else None
        if reg is not None and who.kind == "student":  # a student's turn: the queue's bookkeeping (slot, hand-over)
            q = lab.queue(body.rig)
            t, s = await q.take_now(who)
            return created(s) | {"ticket": q.view(t, who)}
        if reg is not None and who.kind == "anyone" and (reg["queue_length"] or reg["turn"]):
            raise SessionStateError(f"students wait for the rig {body.rig!r}: join the class and its queue "
                                    f"(POST /api/auth/join, then POST /api/rigs/{body.rig}/queue)")
        s = await lab.create(backend, pendulum, cart_weight, who.owner or client_of(request), rig=body.rig,
                             signed_in=who.kind != "anyone")
        if await request.is_disconnected():  # its client stopped waiting: the rig is not held for nobody
            await lab.close(s)
            raise SessionStateError("the client went away before the rig answered: the session was closed")
        return created(s)
    if backend == "quanser" and lab.turns is not None:
        if who.kind == "anyone":
            raise HTTPException(401, detail="the board is operated by a student of the class or the instructor: "
                                            "join with POST /api/auth/join {code, name} and send Authorization: "
                                            "Bearer <token> (anyone may practise on the twin: backend 'sim')",
                                headers={"WWW-Authenticate": "Bearer"})
        if who.kind == "student":  # a student's turn: the queue's bookkeeping (slot, hand-over), and its ticket
            held, s = await lab.turns.take_now(who)
            return created(s) | {"ticket": lab.turns.view(held, who)}
    imperfect = body.imperfect if body.imperfect is not None else who.kind == "student"
    return created(await lab.create(backend, pendulum, cart_weight, who.owner or client_of(request),
                                    imperfect=imperfect, kind=kind, alpha0_deg=body.alpha0_deg))


def created(s: Session) -> dict[str, Any]:
    """A new session as its operator sees it: with the token."""
    return {"id": s.id, "operator_token": s.token, "backend": s.backend, "state": s.state.value,
            "session": s.describe()}


# what an observer needs of a session in a list (the rest, gains and labels, comes over its stream to whoever
# watches it, or to the instructor and its student in full here)
OBSERVED = ("id", "backend", "state", "mode", "t_s", "rig_id", "created_at", "observers", "operator_connected")


def observed(s: Session) -> dict[str, Any]:
    d = s.describe() | {"rig_id": s.rig_id}
    return {k: d[k] for k in OBSERVED if k in d}


@router.get("")
async def list_sessions(request: Request, authorization: Annotated[str | None, Header()] = None,
                        mine: bool = False) -> list[dict[str, Any]]:
    """Every session, open or recently closed (no tokens). With the instructor's key, each names its student
    (or "anonymous twin"), its rig, the run in progress and its age (the room at a glance); ``mine=true`` with
    a student's token: that student's open sessions, with the same fields (the page's list, with End)."""
    lab = lab_of(request)
    if not (authorization or request.cookies.get(COOKIE)):
        if mine:
            raise HTTPException(401, detail="mine=true lists a signed-in student's sessions: send Authorization: "
                                            "Bearer <your token from POST /api/auth/join>",
                                headers={"WWW-Authenticate": "Bearer"})
        return [observed(x) for x in list(lab.sessions.values())]
    who = await person(lab, authorization, request)
    if mine:
        if who.kind == "anyone":
            raise HTTPException(401, detail="mine=true lists a signed-in student's sessions: join the class first")
        chosen = [x for x in lab.live() if x.owner == who.owner and not x.mirror]
    elif who.kind == "instructor":
        chosen = list(lab.sessions.values())
    else:  # a student: their own in full, the others as an observer sees them
        return [x.describe() if who.kind == "student" and x.owner == who.owner else observed(x)
                for x in list(lab.sessions.values())]
    names = await asyncio.to_thread(lambda: {o: lab.people.name_of(o) for o in {x.owner for x in chosen}})
    return [room_row(lab, x, names.get(x.owner, "")) for x in chosen]


def room_row(lab: Lab, s: Session, name: str) -> dict[str, Any]:
    """A session as the instructor's room (and its student) sees it: who, on which rig, doing what, since when."""
    run = (lab.runs.active.get(s.id) or (None,))[0]
    rig = s.rig_id or ("twin" if s.backend == "sim" else lab.turns.rig_id if lab.turns is not None else "board")
    return s.describe() | {
        "student": name or ("anonymous twin" if s.backend == "sim" else "anonymous"), "owner_kind": s.owner.split(":")[0]
        if s.owner.startswith(("student:", "instructor")) else "anyone", "rig": rig,
        "owner": s.owner if s.owner.startswith("student:") else "",  # their notebooks' owner (the console's link)
        "run": {k: run.get(k) for k in ("id", "plan", "state", "progress", "step")} if run else None,
        "age_s": round(max(0.0, REAL.wall() - s.created_at), 1)}


@router.get("/{sid}")
def get_session(sid: str, request: Request) -> dict[str, Any]:
    s = lab_of(request).get(sid)
    return s.describe() | {"events": list(s.events)}


@router.delete("/{sid}")
async def delete(sid: str, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Motor off, then close (operator only)."""
    lab = lab_of(request)
    s = lab.get(sid)
    if await operator(s, authorization, lab) == "instructor":
        tell(s, "the instructor ended this session: the motor was stopped and the rig made ready for the next "
                "student")
        t = lab.turns.holder if lab.turns is not None else None
        if t is not None and t.session is s:  # the student's ticket says who ended the turn
            await lab.turns.leave(t, "the instructor ended your turn")  # type: ignore[union-attr]
            return s.describe()
    await lab.close(s)
    return s.describe()


@router.post("/{sid}/commands")
async def command(sid: str, cmd: Command, request: Request,
                  authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """A command for the rig; 409 if the session's state does not allow it (e.g. tripped: reset first).

    The rig vets every driving command on the twin from the cart's present state and refuses (422,
    with the reason and a way out) what would leave the travel window.
    """
    lab = lab_of(request)
    s = lab.get(sid)
    by = await operator(s, authorization, lab)
    if cmd.type == "heartbeat":
        s.heartbeat()
        return {"accepted": "heartbeat", "warnings": [], "session": s.describe()}
    out = await s.command(cmd.model_dump())
    if by == "instructor" and cmd.type in ("stop", "reset"):
        tell(s, "the instructor stopped the motor of this session" if cmd.type == "stop"
             else "the instructor reset this session")
    return out


@router.post("/{sid}/heartbeat")
async def heartbeat(sid: str, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, str]:
    """Keeps an operator alive: the motor stops 0.5 s after the last sign of the operator."""
    s = lab_of(request).get(sid)
    await operator(s, authorization)
    s.heartbeat()
    return {"status": "ok"}


@router.websocket("/{sid}/stream")
async def stream(ws: WebSocket, sid: str) -> None:
    """Samples, state changes and events. Anyone with the id watches; the operator sends
    ``{"type": "auth", "token": ...}`` as a message (never in the URL, which is logged), then
    ``{"type": "heartbeat"}`` at least every 0.5 s while the motor is driven."""
    lab: Lab = ws.app.state.lab
    try:
        s = lab.find(sid)
    except LabError as exc:  # another replica's session, and the broker does not answer
        await ws.close(code=1013, reason=str(exc.detail)[:120])
        return
    if s is None:
        await ws.close(code=4404, reason="no such session")
        return
    await ws.accept()
    # this server's own protocol takes each frame encoded once for every watcher (lab/hub.py); another's, a queue
    writer = ws.scope.get("extensions", {}).get("gantry.frames")
    sub = None if writer is not None else s.hub.subscribe()
    role = {"operator": False}
    await ws.send_json({"type": "hello", "role": "observer", **s.describe()})
    sub = sub or s.hub.subscribe(writer)  # after the hello: nothing is written to the socket ahead of it

    async def send() -> None:
        told = 0
        while True:
            text = await sub.queue.get()
            if sub.dropped != told:
                await ws.send_json({"type": "dropped", "frames": sub.dropped - told})
                told = sub.dropped
            await ws.send_text(text)

    async def receive() -> None:
        while True:
            raw = await ws.receive_text()
            try:
                msg = json.loads(raw)
            except ValueError:
                continue
            if not isinstance(msg, dict):
                continue
            if msg.get("type") == "auth" and not role["operator"]:
                token = msg.get("token")
                if not isinstance(token, str) or not s.token_ok(token):
                    await ws.close(code=4403, reason="wrong operator token")
                    return
                role["operator"] = True
                s.operator_connected()
                await ws.send_json({"type": "hello", "role": "operator", **s.describe()})
            elif msg.get("type") == "heartbeat" and role["operator"]:
                s.heartbeat()
            elif msg.get("type") == "stop" and role["operator"]:
                with contextlib.suppress(Exception):
                    await s.command({"type": "stop"})

    tasks = [asyncio.create_task(receive())] + ([asyncio.create_task(send())] if writer is None else [])
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    except WebSocketDisconnect:
        pass
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError, Exception):
                await t
        s.hub.unsubscribe(sub)
        if role["operator"]:
            s.operator_disconnected()
        if ws.client_state == WebSocketState.CONNECTED:
            with contextlib.suppress(Exception):
                await ws.close()
