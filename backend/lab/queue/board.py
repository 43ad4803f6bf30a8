"""The board's queue: the rig wired to this server, its queue kept in memory, its tickets on the monotonic
clock. The rules, and how a turn ends and is handed over, are ``rules.py``'s (a rig agent's queue keeps them
too)."""

from __future__ import annotations

import asyncio
import contextlib
import secrets
from collections import deque
from typing import Any

from ...clock import REAL, Clock
from ...errors import LabError, SessionStateError
from ..bookings import Booking, Bookings
from ..people import Principal
from ..session import Session, State
from . import rules
from .rules import BoardTicket, Presence, QueueLab, Ticket


class Turns:
    """The queue of the server's hardware rig (one board per server; a registry of several comes with the broker)."""

    def __init__(self, lab: QueueLab, rig_id: str, slot_s: float, turn_timeout_s: float,
                 bookings: Bookings | None = None, grace_s: float = 60.0, clock: Clock = REAL) -> None:
        self.lab, self.rig_id, self.slot_s, self.turn_timeout_s = lab, rig_id, slot_s, turn_timeout_s
        self.bookings, self.grace_s, self.clock = bookings, grace_s, clock
        self.presence = Presence()
        self.tickets: dict[str, BoardTicket] = {}
        self.waiting: deque[BoardTicket] = deque()
        self.holder: BoardTicket | None = None
        self.flag = ""  # why the rig waits for the instructor
        self.readying = False
        self._lock = asyncio.Lock()

    # ---- what the page and the registry read --------------------------------------------------

    def position(self, t: Ticket) -> int:
        return next((i + 1 for i, w in enumerate(self.waiting) if w is t), 0)

    def wait_s(self, t: Ticket) -> float:
        """The longest the ticket can wait: the holder's slot left, then a whole slot per ticket ahead."""
        return float(self.view(t, t.owner)["wait_s"] or 0.0)

    def view(self, t: Ticket, me: Principal) -> dict[str, Any]:
        return rules.view(t, me, self.rig_id, self.position(t), self.readying, self.holder, self.clock.now(), self.slot_s)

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

    def _mine(self, who: Principal) -> BoardTicket | None:
        return next((t for t in self.tickets.values() if t.owner == who and t.state in ("waiting", "granted")), None)

    def mine(self, who: Principal) -> BoardTicket | None:
        """The principal's ticket that waits or holds the rig (a reload or a new tab finds its turn again)."""
        return self._mine(who)

    async def join(self, who: Principal, wait: bool = False) -> BoardTicket:
        """The principal's ticket (a new one at the back, or the one they hold). Granted at once if the rig is
        free; during a hand-over (tens of seconds) the queue's clock calls them when it is done, unless ``wait``."""
        t = self._mine(who)
        if t is None:
            self._prune()
            t = BoardTicket(secrets.token_urlsafe(16), who, created_mono_s=self.clock.now())
            self.tickets[t.id] = t
            self.waiting.append(t)
        await (self.advance() if wait else self.poke())
        return t

    def _prune(self, keep_s: float = 3600.0) -> None:
        """Finished tickets are kept an hour (their owners may still ask how the turn ended)."""
        now = self.clock.now()
        for tid in [k for k, t in self.tickets.items() if t.state in ("done", "expired") and now - t.created_mono_s > keep_s]:
            del self.tickets[tid]

    async def take_now(self, who: Principal) -> tuple[BoardTicket, Session]:
        """A turn at once, if the rig is free and nobody waits (its ticket, granted, and its session); else 409
        and the way to the queue."""
        booked = self._booked()
        rules.refuse_now(self.rig_id, self.flag, booked, who)
        if self.holder is not None or (self.waiting and booked is None):
            raise rules.in_use(self.rig_id, len(self.waiting))
        t = await self.join(who, wait=True)
        if t.state != "granted" or t.session is None:
            await self.leave(t)
            raise SessionStateError(t.reason or "the rig could not be opened")
        t.session.operated = True  # asked for this very moment: present (the slot and idle expiry still bound it)
        t.seen_mono_s = self.clock.now()
        return t, t.session

    async def leave(self, t: Ticket, reason: str = rules.STUDENT_ENDED) -> None:
        """The student is done (or gives up their place), or the instructor ends the turn (``reason`` says so)."""
        if t.state == "waiting":
            with contextlib.suppress(ValueError):
                self.waiting.remove(_board(t))
            t.state = "done"
        elif t.state == "granted":
            await self._end(_board(t), "done", reason)
        await self.poke()

    async def extend(self, t: Ticket) -> None:
        rules.refuse_extend(t, len(self.waiting))
        _board(t).slot_end_mono_s = self.clock.now() + self.slot_s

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
                    self._closed(h, "done", rules.SESSION_ENDED)
                else:
                    if self.presence.look(h.id, s):
                        h.seen_mono_s = now
                    why = rules.turn_over(h, now, booked, s.operated, self.turn_timeout_s, self.grace_s)
                    if why is not None:
                        await self._end(h, *why, locked=True)
            others = any(x.on_board for x in self.lab.live())  # the instructor's own session
            # in a booked slot only its owner is called (wherever they stand in the queue)
            first = next((w for w in self.waiting if booked is None or w.owner == booked.owner), None)
            if self.holder is None and first is not None and not self.flag and not others:
                t = first
                held = [x for x in self.lab.live() if x.owner == t.owner.owner]
                capped = rules.over_cap(len(held), self.lab.settings.max_sessions_per_client)
                if capped is not None:
                    self.waiting.remove(t)
                    t.state, t.reason = "expired", capped
                    return
                try:
                    session = await self.lab.create("quanser", "long", True, t.owner.owner)
                except LabError as exc:  # not opened again every half second:
                    t.reason = str(getattr(exc, "detail", exc))  # the instructor looks first
                    self.flag = rules.could_not_open("board", t.reason)
                    return
                self.waiting.remove(t)
                t.session, t.state, t.called_mono_s = session, "granted", self.clock.now()
                t.session_id, t.token = session.id, session.token
                t.slot_end_mono_s = self._slot_end(t, booked)
                t.reason = ""
                self.holder = t

    def _booked(self) -> Booking | None:
        return self.bookings.now(self.rig_id, self.clock.wall()) if self.bookings is not None else None

    def _slot_end(self, t: BoardTicket, booked: Booking | None) -> float:
        return self.clock.now() + rules.slot_length(self.bookings, self.rig_id, t.owner, self.slot_s, booked,
                                              self.clock.wall())

    async def _end(self, t: BoardTicket, state: str, reason: str, locked: bool = False) -> None:
        if not locked:
            async with self._lock:
                return await self._end(t, state, reason, locked=True)
        s = t.session
        if s is not None and s.state is not State.CLOSED:
            await self._ready(s)
            await self.lab.close(s, ticketed=False)
        self._closed(t, state, reason)

    def _closed(self, t: BoardTicket, state: str, reason: str) -> None:
        t.state, t.reason = state, reason
        self.presence.forget(t.id)
        if self.holder is t:
            self.holder = None
        why = rules.serious(t.session)
        if why and not self.flag:
            self.flag = why

    async def _ready(self, s: Session) -> None:
        self.readying = True
        try:
            await rules.hand_over(s, self.clock)
        finally:
            self.readying = False


def _board(t: Ticket) -> BoardTicket:
    if not isinstance(t, BoardTicket):
        raise TypeError(f"ticket {t.id} is not the board's")
    return t


__all__ = ["BoardTicket", "Turns"]
