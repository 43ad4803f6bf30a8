"""Turns on a hardware rig: one holder at a time, a FIFO queue, slots, abandoned turns, the hand-over.

A student asks for the rig (``join``) and waits; at the head, when the rig is free and ready, the queue opens
a session for them (they get its operator token through their ticket). A turn ends when the student closes
the session, when the slot is over, when nobody operated it within ``turn_timeout_s`` of being called, or when
its holder has been gone (no operator connection, no heartbeat, no command) for ``grace_s``: a reload or a new
tab within the grace keeps the turn. ``turn_over`` is that rule, for this queue and the agents' alike.

Between two students the rig is made ready in the ending session, before it closes: a benign trip (the
operator lost, the travel window's guard) is reset, the cart is driven back to where the session started
(its encoders are zeroed there, and the next session's travel window is measured from there) and the
pendulum is waited to rest. The server stands in for the operator during that move: it is the gentle,
vetted centring move of the Centre button, inside the rig's own limits, with the watchdog and the server's
heartbeat still in force. A rig that ended in a serious trip (an end stop, the board's watchdog, a plant
error, a stall, a lost rig process) is not moved: it is flagged, and nobody is called until the instructor has
looked at it and cleared it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ...clock import REAL, Clock
from ...errors import LabError, SessionStateError
from ..bookings import Booking, Bookings
from ..people import Principal
from ..session import Session, State

if TYPE_CHECKING:
    from ..lab import Lab

log = logging.getLogger("gantry.turns")
# a trip that a person should look at before the next student (a shadow-twin residual is a model that does not
# fit this rig: it shows in the events, but it does not stop the queue)
SERIOUS = {"end_stop", "watchdog", "plant_error", "stall", "rig_lost"}
CENTRE_WAIT_S = 20.0
REST_WAIT_S = 20.0
REST_RANGE_RAD = 0.01  # the pendulum at rest: alpha within 0.6 degrees over the last second


@dataclass
class Ticket:
    id: str
    owner: Principal
    created_at: float
    state: str = "waiting"  # waiting | granted | expired | done
    session: Session | None = None
    called_at: float | None = None
    slot_end: float | None = None
    reason: str = ""
    # a rig agent's queue (backend/lab/queue/agent.py) keeps these instead of the session, which may be another
    # replica's; its times are the wall's (the replicas share no monotonic clock)
    session_id: str | None = None
    token: str = ""
    rig: str = ""
    seen_at: float | None = None  # the holder last seen (an operator connection, a heartbeat), the queue's clock


class Presence:
    """Is a turn's holder there? An operator connection open, or a sign of them (a heartbeat, a command: the
    session's ``last_activity`` moved) since the last look. A queue looks every tick and keeps when it last saw
    them (``Ticket.seen_at``); ``turn_over`` ends the turn after the grace."""

    def __init__(self) -> None:
        self._marks: dict[str, float] = {}

    def look(self, tid: str, s: Session) -> bool:
        mark, last = s.last_activity, self._marks.get(tid)
        self._marks[tid] = mark
        return s.operator_sockets > 0 or (last is not None and mark != last)

    def forget(self, tid: str) -> None:
        self._marks.pop(tid, None)


def turn_over(h: Ticket, now: float, booked: Booking | None, operated: bool, timeout_s: float,
              grace_s: float) -> tuple[str, str] | None:
    """Why the holder's turn ends now (the ticket's new state and the reason), or None: the rule of both queues.
    ``now`` is on the clock of the ticket's times (this queue's: monotonic; the agents': the wall's)."""
    if booked is not None and h.owner != booked.owner:
        return "done", f"the rig is booked from now by {booked.owner.name}: the motor was stopped and the session closed"
    if h.slot_end is not None and now >= h.slot_end:
        return "done", "the slot is over: the motor was stopped and the session closed"
    if not operated and h.called_at is not None and now - h.called_at > timeout_s:
        return "expired", (f"nobody operated the rig within {timeout_s:g} s of the call: the turn passed to the next "
                           "student")
    if operated and h.seen_at is not None and now - h.seen_at > grace_s:
        return "expired", (f"your page was gone for {grace_s:g} s (no operator connection, no heartbeat): the motor "
                           "was stopped and the turn passed to the next student")
    return None


class Turns:
    """The queue of the server's hardware rig (one board per server; a registry of several comes with the broker)."""

    def __init__(self, lab: Lab, rig_id: str, slot_s: float, turn_timeout_s: float,
                 bookings: Bookings | None = None, grace_s: float = 60.0, clock: Clock = REAL) -> None:
        self.lab, self.rig_id, self.slot_s, self.turn_timeout_s = lab, rig_id, slot_s, turn_timeout_s
        self.bookings, self.grace_s, self.clock = bookings, grace_s, clock
        self.presence = Presence()
        self.tickets: dict[str, Ticket] = {}
        self.waiting: deque[Ticket] = deque()
        self.holder: Ticket | None = None
        self.flag = ""  # why the rig waits for the instructor
        self.readying = False
        self._lock = asyncio.Lock()

    # ---- what the page and the registry read --------------------------------------------------

    def position(self, t: Ticket) -> int:
        return next((i + 1 for i, w in enumerate(self.waiting) if w is t), 0)

    def wait_s(self, t: Ticket) -> float:
        """The longest the ticket can wait: the holder's slot left, then a whole slot per ticket ahead."""
        now = self.clock.now()
        left = max(0.0, (self.holder.slot_end or now) - now) if self.holder else 0.0
        return left + (self.position(t) - 1) * self.slot_s

    def view(self, t: Ticket, me: Principal) -> dict[str, Any]:
        mine = me == t.owner or me.kind == "instructor"
        out: dict[str, Any] = {"ticket": t.id, "rig": self.rig_id, "state": t.state, "position": self.position(t),
                               "reason": t.reason, "session_id": t.session.id if t.session else None,
                               "operator_token": None, "slot_left_s": None, "wait_s": None,
                               "readying": self.readying and t.state == "waiting" and self.position(t) == 1}
        if t.state == "waiting":
            out["wait_s"] = round(self.wait_s(t), 1)
            h = self.holder  # a waiting student watches the rig they wait for
            out["watch_session_id"] = h.session.id if h is not None and h.session is not None else None
        if t.state == "granted" and t.slot_end is not None:
            out["slot_left_s"] = round(max(0.0, t.slot_end - self.clock.now()), 1)
            if mine and t.session is not None:
                out["operator_token"] = t.session.token
        return out

    def state(self) -> str:
        """The board's state: its holder's session, or the instructor's own (not a ticket), decides it."""
        if self.flag:
            return "tripped"
        s = self.holder.session if self.holder else next((x for x in self.lab.live() if x.on_board), None)
        if s is None:
            return "free"
        if s.state is State.TRIPPED:
            return "tripped"
        run = self.lab.runs.active.get(s.id)
        if run is not None and run[0].get("plan") == "commission":
            return "commissioning"
        return "in_use"

    # ---- asking and leaving -------------------------------------------------------------------

    def _mine(self, who: Principal) -> Ticket | None:
        return next((t for t in self.tickets.values() if t.owner == who and t.state in ("waiting", "granted")), None)

    def mine(self, who: Principal) -> Ticket | None:
        """The principal's ticket that waits or holds the rig (a reload or a new tab finds its turn again)."""
        return self._mine(who)

    async def join(self, who: Principal, wait: bool = False) -> Ticket:
        """The principal's ticket (a new one at the back, or the one they hold). Granted at once if the rig is
        free; during a hand-over (tens of seconds) the queue's clock calls them when it is done, unless ``wait``."""
        t = self._mine(who)
        if t is None:
            self._prune()
            t = Ticket(secrets.token_urlsafe(16), who, self.clock.now())
            self.tickets[t.id] = t
            self.waiting.append(t)
        await (self.advance() if wait else self.poke())
        return t

    def _prune(self, keep_s: float = 3600.0) -> None:
        """Finished tickets are kept an hour (their owners may still ask how the turn ended)."""
        now = self.clock.now()
        for tid in [k for k, t in self.tickets.items() if t.state in ("done", "expired") and now - t.created_at > keep_s]:
            del self.tickets[tid]

    async def take_now(self, who: Principal) -> tuple[Ticket, Session]:
        """A turn at once, if the rig is free and nobody waits (its ticket, granted, and its session); else 409
        and the way to the queue."""
        booked = self._booked()
        refuse_now(self.rig_id, self.flag, booked, who)
        if self.holder is not None or (self.waiting and booked is None):
            raise SessionStateError(f"the rig is in use ({len(self.waiting)} waiting): join the queue with "
                                    f"POST /api/rigs/{self.rig_id}/queue")
        t = await self.join(who, wait=True)
        if t.state != "granted" or t.session is None:
            await self.leave(t)
            raise SessionStateError(t.reason or "the rig could not be opened")
        t.session.operated = True  # asked for this very moment: present (the slot and idle expiry still bound it)
        t.seen_at = self.clock.now()
        return t, t.session

    async def leave(self, t: Ticket, reason: str = "the student ended the turn") -> None:
        """The student is done (or gives up their place), or the instructor ends the turn (``reason`` says so)."""
        if t.state == "waiting":
            with contextlib.suppress(ValueError):
                self.waiting.remove(t)
            t.state = "done"
        elif t.state == "granted":
            await self._end(t, "done", reason)
        await self.poke()

    async def extend(self, t: Ticket) -> None:
        if t.state != "granted":
            raise SessionStateError("only a turn that holds the rig can be extended")
        if self.waiting:
            raise SessionStateError(f"{len(self.waiting)} student(s) wait for this rig: the turn cannot be extended")
        t.slot_end = self.clock.now() + self.slot_s

    def clear(self) -> None:
        self.flag = ""

    # ---- the queue's clock --------------------------------------------------------------------

    async def poke(self) -> None:
        """Advance now, unless a hand-over (tens of seconds) holds the queue: its end calls the next student."""
        if not self._lock.locked():
            await self.advance()

    async def advance(self) -> None:
        """End what is over, then call the next student. Run every half second and after every change."""
        async with self._lock:
            h, now, booked = self.holder, self.clock.now(), self._booked()
            if h is not None and h.session is not None:
                s = h.session
                if s.state is State.CLOSED:
                    self._closed(h, "done", "the session ended")
                else:
                    if self.presence.look(h.id, s):
                        h.seen_at = now
                    why = turn_over(h, now, booked, s.operated, self.turn_timeout_s, self.grace_s)
                    if why is not None:
                        await self._end(h, *why, locked=True)
            others = any(x.on_board for x in self.lab.live())  # the instructor's own session
            # in a booked slot only its owner is called (wherever they stand in the queue)
            first = next((w for w in self.waiting if booked is None or w.owner == booked.owner), None)
            if self.holder is None and first is not None and not self.flag and not others:
                t = first
                cap = self.lab.settings.max_sessions_per_client
                held = [x for x in self.lab.live() if x.owner == t.owner.owner]
                if len(held) >= cap:  # theirs to close, not the instructor's to clear: the turn passes on
                    self.waiting.remove(t)
                    t.state, t.reason = "expired", (f"you already had {len(held)} open session(s) (at most {cap}) "
                                                    "when your turn came: it passed to the next student")
                    return
                try:
                    session = await self.lab.create("quanser", "long", True, t.owner.owner)
                except LabError as exc:  # not opened again every half second:
                    t.reason = str(getattr(exc, "detail", exc))  # the instructor looks first
                    self.flag = f"the board could not be opened: {t.reason}"
                    return
                self.waiting.remove(t)
                t.session, t.state, t.called_at = session, "granted", self.clock.now()
                t.slot_end = self._slot_end(t, booked)
                t.reason = ""
                self.holder = t

    def _booked(self) -> Booking | None:
        return self.bookings.now(self.rig_id, self.clock.wall()) if self.bookings is not None else None

    def _slot_end(self, t: Ticket, booked: Booking | None) -> float:
        return self.clock.now() + slot_length(self.bookings, self.rig_id, t.owner, self.slot_s, booked,
                                              self.clock.wall())

    async def _end(self, t: Ticket, state: str, reason: str, locked: bool = False) -> None:
        if not locked:
            async with self._lock:
                return await self._end(t, state, reason, locked=True)
        s = t.session
        if s is not None and s.state is not State.CLOSED:
            await self._ready(s)
            await self.lab.close(s, ticketed=False)
        self._closed(t, state, reason)

    def _closed(self, t: Ticket, state: str, reason: str) -> None:
        t.state, t.reason = state, reason
        self.presence.forget(t.id)
        if self.holder is t:
            self.holder = None
        why = serious(t.session)
        if why and not self.flag:
            self.flag = why

    async def _ready(self, s: Session) -> None:
        self.readying = True
        try:
            await hand_over(s, self.clock)
        finally:
            self.readying = False


def refuse_now(rig_id: str, flag: str, booked: Booking | None, who: Principal) -> None:
    """A turn at once is refused (409) while the rig waits for the instructor or is someone else's booking."""
    if flag:
        raise SessionStateError(f"the rig waits for the instructor: {flag}")
    if booked is not None and booked.owner != who:
        raise SessionStateError(f"the rig is booked by {booked.owner.name} until {_clock(booked.end)} UTC: "
                                f"join the queue with POST /api/rigs/{rig_id}/queue")


def slot_length(bookings: Bookings | None, rig_id: str, owner: Principal, slot_s: float,
                booked: Booking | None, wall: float) -> float:
    """A slot from ``wall`` (s): a whole one, to the end of the owner's booking, or to the start of someone else's."""
    if booked is not None:
        return booked.end - wall
    nxt = bookings.next_start(rig_id, owner, wall) if bookings is not None else None
    return min(slot_s, nxt - wall) if nxt is not None else slot_s


def serious(s: Session | None) -> str:
    """The last serious trip of a session (see SERIOUS), as the flag says it ("" if none)."""
    last = next((e for e in reversed(s.events) if e.get("kind") in SERIOUS), None) if s is not None else None
    return f"{last['kind']}: {last.get('detail', '')}".strip() if last is not None else ""


async def hand_over(s: Session, clock: Clock = REAL) -> None:
    """The hand-over: the cart back to where the session started, the pendulum at rest (see the module)."""
    try:
        await s.command({"type": "stop"})
        if any(e.get("kind") in SERIOUS for e in s.events):
            return  # not moved: flagged for the instructor as the turn closes
        if s.state is State.TRIPPED:  # a benign trip: the operator lost, the travel window's guard
            await s.command({"type": "reset"})
        if not s.describe().get("commissioned", True):
            return  # a board that has not passed commissioning takes no centring move
        # by count, not by time or index: the student's own centring may have sent its "centred" event
        # ahead of the samples before it (rows go in 40 ms chunks), and the deque keeps only the last 100
        seen = s.events_seen
        await s.command({"type": "centre", "to_m": 0.0})
        deadline = clock.now() + CENTRE_WAIT_S
        while clock.now() < deadline and s.state is State.RUNNING:
            s.heartbeat()  # the server stands in for the operator during the hand-over move
            if any(e.get("kind") == "centred" for e in s.events_since(seen)):
                break
            await clock.sleep(0.1)
        deadline = clock.now() + REST_WAIT_S
        while clock.now() < deadline:
            t1 = s.t_samples_s
            rows = s.rows_between(t1 - 1.0, t1)
            if len(rows) > 10 and float(np.ptp(rows[:, 2])) < REST_RANGE_RAD:
                break
            await clock.sleep(0.2)
    except LabError as exc:
        log.warning("hand-over of session %s: %s", s.id, getattr(exc, "detail", exc))


def _clock(wall: float) -> str:
    return time.strftime("%H:%M", time.gmtime(wall))
