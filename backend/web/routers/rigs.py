"""The lab's rigs and the board's queue: who holds a rig, who waits, and the instructor's hand on each."""

from __future__ import annotations

import asyncio
import contextlib
import time
from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, Header, HTTPException, Path, Query, Request, WebSocket, WebSocketDisconnect

from ...errors import LabError, SessionStateError
from ...lab.bookings import MAX_AHEAD, MAX_S, TERM_S, OverlapError
from ...lab.lab import Lab
from ...lab.people import ANYONE, Principal
from ...lab.queue.agent import RigQueue
from ...lab.queue.board import Turns
from ...lab.queue.rules import Ticket
from ...lab.session import Session, State
from ...schemas.common import ErrorOut
from ...schemas.people import AnyRigIn, BookingIn
from ..auth import instructor, lab_of, person
from ..errors import unprocessable
from .sessions import tell

router = APIRouter(prefix="/api", tags=["rigs"], responses={
    401: {"model": ErrorOut, "description": "no token, or one nobody issued"},
    403: {"model": ErrorOut, "description": "not yours, or the instructor's only"},
    404: {"model": ErrorOut, "description": "no such rig or ticket"},
    409: {"model": ErrorOut, "description": "not now (the rig is flagged, or the turn cannot be extended)"},
})
RigId = Annotated[str, Path(min_length=1, max_length=40)]
TicketId = Annotated[str, Path(min_length=1, max_length=40)]


def signed_in(who: Principal) -> None:
    """A queue's place or a booking is a person's: 401 for anyone who has not joined the class."""
    if who.kind == "anyone":
        raise HTTPException(401, detail="join the class first: POST /api/auth/join {code, name}, then send "
                                        "Authorization: Bearer <token>", headers={"WWW-Authenticate": "Bearer"})


def _turns(lab: Lab, rig_id: str) -> Turns | RigQueue:
    """The rig's queue: the board's, or a rig agent's (shared through the broker)."""
    t = lab.turns
    if t is None or t.rig_id != rig_id:
        if lab.broker is not None and lab.broker.rig(rig_id) is not None:
            return lab.queue(rig_id)
        if rig_id == "twin":
            raise HTTPException(422, detail=[{"loc": ["path", "rig_id"], "type": "value_error",
                                              "msg": "the twin needs no queue: anyone may open a session on it "
                                                     "(POST /api/sessions with backend 'sim')"}])
        raise HTTPException(404, detail=f"no rig {rig_id!r} here (GET /api/rigs lists them)")
    return t


@router.get("/rigs")
def rigs(request: Request) -> list[dict[str, Any]]:
    """Every rig of this lab: the twin pool (anyone, no queue) and the board if the server drives one."""
    lab = lab_of(request)
    twins = [x for x in lab.live() if x.backend == "sim" and x.rig_id is None]
    out: list[dict[str, Any]] = [{
        "id": "twin", "name": "Digital twin", "kind": "twin", "state": "free", "queue_length": 0, "holder": None,
        "sessions": len(twins), "slot_s": None}]
    t = lab.turns
    if t is not None:
        s = lab.settings
        board = next((x for x in lab.live() if x.on_board), None)
        h = t.holder
        holder = ({"kind": h.owner.kind, "id": h.owner.id, "name": h.owner.name} if h is not None
                  else {"kind": "instructor", "id": "instructor", "name": "instructor"} if board is not None else None)
        out.append({"id": t.rig_id, "name": s.rig_name or f"IP02 on {lab.board}", "kind": "quanser",
                    "state": t.state(),
                    "queue_length": len(t.waiting), "holder": holder, "sessions": int(board is not None),
                    "session_id": board.id if board else None, "slot_s": t.slot_s, "flag": t.flag or None})
    return out + _remote(lab)


def _remote(lab: Lab) -> list[dict[str, Any]]:
    """The rig agents on the broker: offline when the agent's key lapsed, in use while a session holds it."""
    if lab.broker is None:
        return []
    try:
        registered = lab.broker.rigs()
    except LabError:  # Redis does not answer: this server's own rigs still list (and the log says why)
        return []
    out = []
    for r in registered:
        state, session = _agent_state(lab, r)
        held = session is not None
        holder = None
        if session is not None:
            owner = session.owner
            kind = owner.split(":", 1)[0] if owner.startswith(("student:", "instructor")) else "anyone"
            holder = {"kind": kind, "id": owner.split(":", 1)[-1], "name": lab.people.name_of(owner) or owner}
        out.append({"id": r["id"], "name": r["name"], "kind": r["kind"], "state": state,
                    "queue_length": r["queue_length"], "holder": holder, "sessions": int(held),
                    "session_id": session.id if session is not None else None,
                    "slot_s": r.get("slot_s") or lab.settings.slot_s, "flag": r["flag"] or None, "host": r["host"],
                    "ready": bool(r.get("ready"))})
    return out


def _agent_state(lab: Lab, r: dict[str, Any]) -> tuple[str, Session | None]:
    """A rig agent's rig's state (``r``, as ``Broker.rigs`` gives it) and the live session holding it."""
    sid = r["holder_session"]
    session = lab.find(sid) if sid else None
    if session is not None and session.state is State.CLOSED:
        session = None
    state = ("offline" if not r["alive"] else "tripped" if r["flag"] or (session and session.state is State.TRIPPED)
             else "commissioning" if session is not None and r["commissioning"]
             else "in_use" if session is not None else "free")
    return state, session


@router.post("/rigs/{rig_id}/queue", status_code=201)
async def queue(rig_id: RigId, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Ask for the board (a student, or the instructor): a ticket and your place. At the head, with the rig
    free and ready, the ticket is granted: ``GET /api/tickets/{ticket}`` then has your session and its token.
    Asking again returns the ticket you already have."""
    lab = lab_of(request)
    t = _turns(lab, rig_id)
    who = await person(lab, authorization, request)
    signed_in(who)
    ticket = await t.join(who)
    return t.view(ticket, who)


def _find_ticket(lab: Lab, tid: str) -> tuple[Turns | RigQueue, Ticket] | None:
    """A ticket of the board's queue, or (with a broker) of any rig agent's queue, whichever replica issued it."""
    t = lab.turns
    if t is not None and tid in t.tickets:
        return t, t.tickets[tid]
    rig_id = lab.broker.ticket_rig(tid) if lab.broker is not None else None
    if rig_id is None:
        return None
    q = lab.queue(rig_id)
    found = q.ticket(tid)
    return (q, found) if found is not None else None


@router.post("/queue", status_code=201)
async def queue_any(body: AnyRigIn, request: Request,
                    authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Ask for any rig of a kind (a student, or the instructor): a free one at once, else a place in the
    shortest queue (the rig is chosen now; the ticket names it). 409 if every rig of the kind is offline or
    waits for the instructor."""
    lab = lab_of(request)
    who = await person(lab, authorization, request)
    signed_in(who)
    listed = [r for r in rigs(request) if r["kind"] == body.kind and r["id"] != "twin"]
    if not listed:
        raise unprocessable("kind", f"this lab has no {body.kind} rig to queue for"
                            + (": anyone may open a session on the twin (POST /api/sessions)"
                               if body.kind == "twin" else ""))
    open_ = [r for r in listed if r["state"] in ("free", "in_use", "commissioning")]
    if not open_:
        raise SessionStateError(f"every {body.kind} rig is offline or waits for the instructor: "
                                + ", ".join(f"{r['id']} ({r['state']})" for r in listed))
    best = min(open_, key=lambda r: (r["queue_length"] + (r["state"] != "free"), r["id"]))
    t = _turns(lab, best["id"])
    return t.view(await t.join(who), who)


async def _ticket(request: Request, tid: str, authorization: str | None,
                  own: bool = True) -> tuple[Turns | RigQueue, Ticket]:
    lab = lab_of(request)
    got = _find_ticket(lab, tid)
    if got is None:
        raise HTTPException(404, detail=f"no ticket {tid!r}")
    t, ticket = got
    who = await person(lab, authorization, request)
    if own and who != ticket.owner and who.kind != "instructor":
        raise HTTPException(403, detail="this ticket is another student's")
    return t, ticket


@router.get("/tickets")
async def my_tickets(request: Request, authorization: Annotated[str | None, Header()] = None) -> list[dict[str, Any]]:
    """Your tickets that wait or hold a rig, each as ``GET /api/tickets/{ticket}`` gives it (with your operator
    token once granted): a reload or a new tab finds its place or its turn again (back within the grace, the
    turn is still yours)."""
    lab = lab_of(request)
    who = await person(lab, authorization, request)
    signed_in(who)
    queues: list[Turns | RigQueue] = [lab.turns] if lab.turns is not None else []
    if lab.broker is not None:
        queues += [lab.queue(r["id"]) for r in lab.broker.rigs()]
    return [q.view(t, who) for q in queues if (t := q.mine(who)) is not None]


@router.get("/tickets/{tid}")
async def ticket(tid: TicketId, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Your place (``position``, 1 = next; ``wait_s`` the longest wait), or your turn once ``granted``:
    ``session_id`` and ``operator_token`` (to the ticket's owner only) and ``slot_left_s``."""
    t, tk = await _ticket(request, tid, authorization, own=False)
    who = await person(lab_of(request), authorization, request)
    return t.view(tk, who)


@router.websocket("/tickets/{tid}/stream")
async def ticket_stream(ws: WebSocket, tid: str) -> None:
    """The ticket's view (as ``GET /api/tickets/{ticket}`` gives it) pushed when it changes: the place, the
    call, the end; and every 5 s for the waits. Send ``{"type": "auth", "token": <your token>}`` first to
    get your session's operator token when the turn comes. Closes after the turn has ended."""
    lab: Lab = ws.app.state.lab
    try:
        got = _find_ticket(lab, tid)
    except LabError:  # the broker does not answer
        got = None
    if got is None:
        await ws.close(code=4404, reason="no such ticket")
        return
    t, tk = got
    await ws.accept()
    who = ANYONE
    with contextlib.suppress(TimeoutError, ValueError, KeyError, WebSocketDisconnect):
        first = await asyncio.wait_for(ws.receive_json(), 5.0)
        if isinstance(first, dict) and first.get("type") == "auth" and isinstance(first.get("token"), str):
            found = await asyncio.to_thread(lab.people.principal, f"Bearer {first['token']}")
            who = found or ANYONE
    last: dict[str, Any] | None = None
    sent = 0.0
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            view = t.view(tk, who)
            steady = {k: v for k, v in view.items() if k not in ("wait_s", "slot_left_s")}
            if steady != last or time.monotonic() - sent > 5.0:
                await ws.send_json(view)
                last, sent = steady, time.monotonic()
            if view["state"] in ("done", "expired"):
                await ws.close()
                return
            await asyncio.sleep(0.25)


@router.post("/tickets/{tid}/extend")
async def extend(tid: TicketId, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """A whole slot more from now, while nobody waits (409 if someone does)."""
    t, tk = await _ticket(request, tid, authorization)
    await t.extend(tk)
    return t.view(tk, tk.owner)


@router.delete("/tickets/{tid}")
async def leave(tid: TicketId, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Leave the queue, or end your turn (the rig is made ready for the next student)."""
    t, tk = await _ticket(request, tid, authorization)
    await t.leave(tk)
    return t.view(tk, tk.owner)


@router.post("/rigs/{rig_id}/stop")
async def stop(rig_id: RigId, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """STOP every session on the rig (instructor): the motor off now, the session kept (reset to go on)."""
    lab = lab_of(request)
    await instructor(lab, authorization)
    remote = lab.broker.rig(rig_id) if lab.broker else None
    if remote is not None:  # an agent's rig: its session, whichever replica opened it
        held = lab.find(remote["holder_session"]) if remote["holder_session"] else None
        targets = [held] if held is not None and held.state is not State.CLOSED else []
    elif rig_id == "twin":
        targets = [x for x in lab.live() if x.backend == "sim" and x.rig_id is None]
    else:
        _turns(lab, rig_id)
        targets = [x for x in lab.live() if x.on_board]
    stopped = []
    for s in targets:
        with contextlib.suppress(HTTPException, LabError):
            await s.command({"type": "stop"})
            stopped.append(s.id)
            tell(s, f"the instructor stopped every session on {'the twin' if rig_id == 'twin' else 'this rig'}")
    return {"stopped": stopped}


@router.post("/rigs/{rig_id}/clear")
async def clear(rig_id: RigId, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """The instructor has looked at a flagged rig (after an end stop, a watchdog, a fault): call the next student."""
    lab = lab_of(request)
    await instructor(lab, authorization)
    t = _turns(lab, rig_id)
    if isinstance(t, RigQueue):
        h = t.holder
        held = lab.find(h.session_id) if h is not None and h.session_id else None
        tripped = held is not None and held.state is State.TRIPPED
    else:
        tripped = any(x.on_board and x.state is State.TRIPPED for x in lab.live()) and t.holder is not None
    if tripped:
        raise SessionStateError("the rig's session is tripped: reset it (or end it) first")
    t.clear()
    await t.poke()
    if isinstance(t, RigQueue):
        reg = lab.broker.rig(rig_id) if lab.broker is not None else None
        state = _agent_state(lab, reg)[0] if reg is not None else "offline"
    else:
        state = t.state()
    return {"id": t.rig_id, "state": state, "queue_length": len(t.waiting)}


@router.post("/bookings", status_code=201)
async def book(body: BookingIn, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Book the board for a time slot (a student or the instructor): ahead of the queue for its whole length;
    a turn granted before it ends where it begins. 409 if it overlaps another booking."""
    lab = lab_of(request)
    _turns(lab, body.rig_id)
    who = await person(lab, authorization, request)
    signed_in(who)
    start, end = body.start.timestamp(), body.end.timestamp()
    if end <= start:
        raise unprocessable("end", f"the slot must end after it starts ({body.start.isoformat()})")
    if end - start > MAX_S:
        raise unprocessable("end", f"a booking lasts at most {MAX_S / 3600:g} h")
    if end <= time.time():
        raise unprocessable("end", "the slot is over already: book a time to come")
    if start > time.time() + TERM_S:
        raise unprocessable("start", f"a booking starts within {TERM_S / 86400:g} days (a term) from now, not "
                                     f"{body.start.isoformat()}")
    if who.kind == "student":
        ahead = [b for b in await asyncio.to_thread(lab.bookings.list, body.rig_id) if b.owner == who]
        if len(ahead) >= MAX_AHEAD:
            raise SessionStateError(f"you have {len(ahead)} bookings to come (at most {MAX_AHEAD} each): cancel one "
                                    "first (DELETE /api/bookings/{id})")
    try:
        b = await asyncio.to_thread(lab.bookings.add, body.rig_id, who, start, end)
    except OverlapError as exc:
        o = exc.other
        by = f" by {o.owner.name}" if who.kind == "instructor" else ""  # names are the instructor's to see
        raise SessionStateError(f"the rig is booked from {_iso(o.start)} to {_iso(o.end)}{by}: "
                                "choose a slot that does not overlap it") from None
    return b.wire() | {"start": _iso(b.start), "end": _iso(b.end)}


@router.get("/bookings")
async def bookings(request: Request, rig_id: Annotated[str | None, Query(max_length=40)] = None,
                   authorization: Annotated[str | None, Header()] = None) -> list[dict[str, Any]]:
    """The bookings still to come or running, soonest first: whose each is, by name, for the instructor (and
    a student's own, marked ``mine``); for everyone else only when the rig is taken."""
    lab = lab_of(request)
    who = await person(lab, authorization, request)
    got = await asyncio.to_thread(lab.bookings.list, rig_id)
    out = []
    for b in got:
        row = b.wire() | {"start": _iso(b.start), "end": _iso(b.end), "mine": b.owner == who}
        if who.kind != "instructor" and b.owner != who:
            row["owner"] = {"kind": b.owner.kind}
        out.append(row)
    return out


@router.delete("/bookings/{bid}")
async def cancel(bid: TicketId, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, str]:
    """Cancel a booking (its owner, or the instructor)."""
    lab = lab_of(request)
    b = await asyncio.to_thread(lab.bookings.get, bid)
    if b is None:
        raise HTTPException(404, detail=f"no booking {bid!r}")
    who = await person(lab, authorization, request)
    if who != b.owner and who.kind != "instructor":
        raise HTTPException(403, detail="this booking is someone else's")
    await asyncio.to_thread(lab.bookings.cancel, bid)
    return {"cancelled": bid}


def _iso(wall: float) -> str:
    return datetime.fromtimestamp(wall, tz=UTC).isoformat().replace("+00:00", "Z")


@router.get("/rigs/{rig_id}/queue")
async def waiting(rig_id: RigId, request: Request, authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Who holds the board and who waits, by name (instructor)."""
    lab = lab_of(request)
    await instructor(lab, authorization)
    t = _turns(lab, rig_id)
    h = t.holder
    return {"holder": t.view(h, ANYONE) | {"name": h.owner.name} if h is not None else None,  # no token here
            "waiting": [{"name": w.owner.name, "position": t.position(w), "wait_s": round(t.wait_s(w), 1)}
                        for w in t.waiting], "flag": t.flag or None}
