"""The queue of a rig agent's rig, shared by every web replica through Redis (``--broker``).

The rules are ``rules.py``'s, the board's own: a FIFO queue, a slot per turn, a turn that passes on when nobody
operates it, bookings ahead of the queue, the hand-over between two students, a serious trip flagged for the
instructor. What changes is where the state lives and who acts on it:

- the waiting tickets are a Redis list (joining is one RPUSH, leaving one LREM: atomic whichever replica is
  asked); a ticket is a JSON value any replica reads;
- the turn is a key that names the ticket holding the rig. A replica claims it (SET NX) before it opens the
  session, so two replicas never call two students; the session's own replica then keeps it alive as it keeps
  the rig's holder key (``broker.replica.Broker``), so a turn whose web server died lapses with it;
- the session's replica (its "home", where the session really is) ends the turn: the slot, the abandoned
  call, a holder gone past the grace, a booking that begins, the student's leave (asked on any replica), and it
  runs the hand-over (the rule is ``rules.turn_over``);
- a holder is seen by whichever replica has their operator connection (the session or its mirror): it writes
  when, and the home reads it;
- one replica at a time (the clerk, a lease) calls the next student, by opening the session itself.

Slot ends and calls are wall-clock seconds (``AgentTicket.slot_end_wall_s``): the replicas share no monotonic
clock (a lab's machines keep their clocks by NTP, well within the half second the queue's clock ticks at).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import secrets
from collections.abc import Iterator
from typing import Any

import redis

from ...broker import wire
from ...broker.replica import down
from ...clock import REAL, Clock
from ...errors import LabError, SessionStateError
from ..bookings import Booking
from ..people import ANYONE, Principal
from ..session import Session, State
from . import rules
from .rules import AgentTicket, BrokerLab, Presence, Ticket

log = logging.getLogger("gantry.queue")
CLAIM_TTL_S = 60.0  # a turn claimed while its session opens (a board's rig process takes seconds to start)
LEAVE_WAIT_S = 60.0  # a leave asked on another replica waits this long for the hand-over there
CALL_WAIT_S = 15.0  # a leave while its ticket is being called waits this long for the call (a rig opens in 10 s)


class RigQueue:
    def __init__(self, lab: BrokerLab, rig_id: str, clock: Clock = REAL) -> None:
        assert lab.broker is not None
        self.lab, self.rig_id, self.broker, self.clock = lab, rig_id, lab.broker, clock
        self.r = lab.broker.r
        self._lock = asyncio.Lock()
        self._q = wire.queue_key(rig_id)
        self._turn, self._clerk = wire.queue_key(rig_id, "turn"), wire.queue_key(rig_id, "clerk")
        self._flag, self._readying = wire.queue_key(rig_id, "flag"), wire.queue_key(rig_id, "readying")
        self._slot = (lab.settings.slot_s, 0.0)  # the rig's slot (its agent's GANTRY_SLOT_S), and when it was read
        self.turn_timeout_s, self.grace_s = lab.settings.turn_timeout_s, lab.settings.turn_grace_s
        self.presence = Presence()
        self._ending: set[str] = set()  # tickets this replica is ending (a leave here, or the clock)

    @contextlib.contextmanager
    def _redis(self) -> Iterator[None]:
        try:
            yield
        except redis.RedisError as exc:
            raise down(exc) from None

    @property
    def slot_s(self) -> float:
        """The rig's own slot, as its agent registered it (read again after a second)."""
        if self.clock.now() - self._slot[1] > 1.0:
            reg = self.broker.rig(self.rig_id)
            self._slot = (float((reg or {}).get("slot_s") or self._slot[0]), self.clock.now())
        return self._slot[0]

    # ---- tickets in Redis ---------------------------------------------------------------------

    def ticket(self, tid: str) -> AgentTicket | None:
        with self._redis():
            raw = self.r.get(wire.ticket_key(tid))
        return self._fresh(AgentTicket.parse(raw)) if raw is not None else None

    def _fresh(self, t: AgentTicket, turn: Any = False) -> AgentTicket:
        """The ticket, done if its turn lapsed (``turn``: the turn's key as read with it, if it was)."""
        if t.state == "granted" and t.id not in self._ending:
            with self._redis():  # read again after the turn: a turn that ended saved its ticket before letting go
                lapsed = (self.r.get(self._turn) if turn is False else turn) != t.id.encode() and json.loads(
                    self.r.get(wire.ticket_key(t.id)) or "{}").get("state") == "granted"
            if lapsed:  # the turn lapsed with its web server: the agent closed the session, the rig's watch
                self._save(t, "done", "the web server that held your session stopped: the motor was stopped and "
                                      "the session closed")  # stopped the motor
        return t

    def _save(self, t: AgentTicket, state: str | None = None, reason: str | None = None) -> None:
        if state is not None:
            t.state = state
        if reason is not None:
            t.reason = reason
        over = t.state in ("done", "expired")
        with self._redis():  # kept while it waits or holds the rig (a long queue waits for hours), then an hour or two
            self.r.set(wire.ticket_key(t.id), t.stored(self.rig_id), px=int(wire.TICKET_KEEP_S * 1000) if over else None)
            if over:
                wire.release(self.r, self._mine(t.owner), t.id)

    def _mine(self, who: Principal) -> str:
        return wire.queue_key(self.rig_id, f"mine:{who.owner}")

    def _seen(self, tid: str) -> str:
        return wire.queue_key(self.rig_id, f"seen:{tid}")

    def mine(self, who: Principal) -> AgentTicket | None:
        """The principal's ticket that waits or holds the rig (a reload or a new tab finds its turn again)."""
        with self._redis():
            tid = self.r.get(self._mine(who))
        t = self.ticket(_text(tid)) if tid else None
        return t if t is not None and t.state in ("waiting", "granted") else None

    # ---- what the page and the registry read --------------------------------------------------

    @property
    def waiting(self) -> list[AgentTicket]:
        with self._redis():
            ids = [_text(x) for x in self.r.lrange(self._q, 0, -1)]
        return [t for t in (self.ticket(i) for i in ids) if t is not None]

    @property
    def holder(self) -> AgentTicket | None:
        with self._redis():
            tid = self.r.get(self._turn)
        t = self.ticket(_text(tid)) if tid else None
        return t if t is not None and t.state == "granted" else None

    @property
    def flag(self) -> str:
        with self._redis():
            raw = self.r.get(self._flag)
        return _text(raw) if raw else ""

    def position(self, t: Ticket) -> int:
        return int(self.view(t, ANYONE)["position"])

    def wait_s(self, t: Ticket) -> float:
        return float(self.view(t, ANYONE)["wait_s"] or 0.0)

    def view(self, t: Ticket, me: Principal) -> dict[str, Any]:
        """The ticket as its owner sees it, read in one round trip (two while it waits): a pushed ticket is
        read four times a second."""
        with self._redis():
            pipe = self.r.pipeline(transaction=False)
            pipe.get(wire.ticket_key(t.id))
            pipe.lpos(self._q, t.id)
            pipe.exists(self._readying)
            pipe.get(self._turn)
            raw, at, readying, turn = pipe.execute()
            t = self._fresh(AgentTicket.parse(raw), turn) if raw is not None else AgentTicket.of(t)
            held = self.r.get(wire.ticket_key(_text(turn))) if t.state == "waiting" and turn else None
            ahead = AgentTicket.parse(held) if held else None
        pos = int(at) + 1 if t.state == "waiting" and isinstance(at, int) else 0
        return rules.view(t, me, self.rig_id, pos, bool(readying), ahead, self.clock.wall(), self.slot_s)

    # ---- asking and leaving -------------------------------------------------------------------

    async def join(self, who: Principal) -> AgentTicket:
        """The principal's ticket: a new one at the back, or the one they hold."""
        with self._redis():
            tid = self.r.get(self._mine(who))
        t = self.ticket(_text(tid)) if tid else None
        if t is None or t.state not in ("waiting", "granted"):
            t = AgentTicket(secrets.token_urlsafe(16), who, rig=self.rig_id, created_wall_s=self.clock.wall())
            self._save(t)
            with self._redis():
                self.r.set(self._mine(who), t.id)  # until the ticket is over
                self.r.rpush(self._q, t.id)
        await self.poke()
        return t

    async def take_now(self, who: Principal) -> tuple[AgentTicket, Session]:
        """A turn at once, if the rig is free and nobody waits (its ticket, granted, and its session); else 409
        and the way to the queue."""
        booked = self._booked()
        rules.refuse_now(self.rig_id, self.flag, booked, who)
        with self._redis():
            n, held = self.r.llen(self._q), self.r.get(self._mine(who))
        have = self.ticket(_text(held)) if held else None
        if have is not None and have.state in ("waiting", "granted"):
            raise SessionStateError(f"you have a ticket for this rig already ({have.state}): GET /api/tickets/{have.id}")
        if n and booked is None:
            raise rules.in_use(self.rig_id, n)
        t = AgentTicket(secrets.token_urlsafe(16), who, rig=self.rig_id, created_wall_s=self.clock.wall())
        session = await self._grant(t, booked, queued=False)
        if session is None:
            raise SessionStateError(f"the rig {self.rig_id!r} is in use: join the queue with "
                                    f"POST /api/rigs/{self.rig_id}/queue")
        with self._redis():
            self.r.set(self._mine(who), t.id)  # until the ticket is over
            self.r.set(self._seen(t.id), repr(self.clock.wall()), px=int(wire.TICKET_KEEP_S * 1000))
        session.operated = True  # asked for this very moment: present (the slot and idle expiry still bound it)
        return t, session

    async def leave(self, t: Ticket) -> None:
        """The student is done, or gives up their place; a turn is ended by its session's replica."""
        t = self.ticket(t.id) or AgentTicket.of(t)
        if t.state == "waiting":
            leave_key = wire.queue_key(self.rig_id, f"leave:{t.id}")
            deadline = self.clock.now() + CALL_WAIT_S
            while True:
                with self._redis():
                    removed = self.r.lrem(self._q, 1, t.id)
                    if not removed:  # being called right now: its turn, once granted, ends at once (_home)
                        self.r.set(leave_key, "1", px=int(LEAVE_WAIT_S * 1000))
                if removed:  # still in the queue (or put back by a call that failed)
                    self._save(t, "done", "you left the queue")
                    return
                t = self.ticket(t.id) or t
                if t.state != "waiting":
                    break
                if self.clock.now() >= deadline:  # in no queue and never granted: left (a late grant ends at once)
                    self._save(t, "done", "you left the queue")
                    return
                await self.clock.sleep(0.1)  # the call under way: granted (then ended below) or put back
        if t.state != "granted" or t.session_id is None:
            return
        s = self.lab.sessions.get(t.session_id)
        if s is not None and not s.mirror:
            async with self._lock:  # not beside the clock's own end of the turn
                if (self.ticket(t.id) or t).state == "granted":
                    await self._end(t, s, "done", rules.STUDENT_ENDED)
            return
        mirror = self.lab.find(t.session_id)  # the session's replica makes the rig ready: asked through the rig
        with self._redis():
            self.r.set(wire.queue_key(self.rig_id, f"leave:{t.id}"), "1", px=int(LEAVE_WAIT_S * 1000))
        deadline = self.clock.now() + LEAVE_WAIT_S
        while self.clock.now() < deadline and (self.ticket(t.id) or t).state == "granted":
            await self.clock.sleep(0.1)
        if (self.ticket(t.id) or t).state == "granted" and mirror is not None:  # its replica does not answer
            await mirror.close()

    async def extend(self, t: Ticket) -> None:
        t = self.ticket(t.id) or AgentTicket.of(t)
        if t.state != "granted":
            rules.refuse_extend(t, 0)
        with self._redis():
            n = self.r.llen(self._q)
        rules.refuse_extend(t, n)
        t.slot_end_wall_s = self.clock.wall() + self.slot_s
        self._save(t)

    def clear(self) -> None:
        with self._redis():
            self.r.delete(self._flag)

    # ---- the queue's clock --------------------------------------------------------------------

    async def poke(self) -> None:
        if not self._lock.locked():
            await self.advance()

    async def advance(self, reg: dict[str, Any] | None = None) -> None:
        """End the turn this replica's session holds if it is over; call the next student if this replica is
        the clerk. Every half second on every replica, and after every change."""
        async with self._lock:
            reg = reg if reg is not None else self.broker.rig(self.rig_id)
            if reg is None:
                return
            self._slot = (float(reg.get("slot_s") or self._slot[0]), self.clock.now())
            h = self.holder
            s = self.lab.sessions.get(h.session_id) if h is not None and h.session_id else None
            if h is not None and s is not None and self.presence.look(h.id, s):  # here (the session or its mirror)
                with self._redis():
                    self.r.set(self._seen(h.id), repr(self.clock.wall()), px=int(wire.TICKET_KEEP_S * 1000))
            if h is not None and s is not None and not s.mirror:
                await self._home(h, s)
                h = self.holder
            if h is None and self._clerk_lease():
                await self._call(reg)

    async def _home(self, h: AgentTicket, s: Session) -> None:
        """The turn's own replica: is it over?"""
        now, booked = self.clock.wall(), self._booked()
        with self._redis():
            leaving = self.r.delete(wire.queue_key(self.rig_id, f"leave:{h.id}"))
            operated = s.operated or bool(self.r.exists(wire.session_key(s.id) + ":operated"))
            seen = self.r.get(self._seen(h.id))
        h.seen_wall_s = float(seen) if seen else None
        if s.state is State.CLOSED:
            self._closed(h, s, "done", rules.SESSION_ENDED)
        elif leaving:
            await self._end(h, s, "done", rules.STUDENT_ENDED)
        elif (why := rules.turn_over(h, now, booked, operated, self.turn_timeout_s, self.grace_s)) is not None:
            await self._end(h, s, *why)

    def _clerk_lease(self) -> bool:
        me, ttl = self.broker.replica_id, int(wire.CLERK_TTL_S * 1000)
        with self._redis():
            if self.r.set(self._clerk, me, nx=True, px=ttl):
                return True
            return self.r.get(self._clerk) == me.encode() and bool(self.r.pexpire(self._clerk, ttl))

    async def _call(self, reg: dict[str, Any]) -> None:
        """The clerk calls the first student who may have the rig now (in a booked slot, only its owner)."""
        if self.flag or not reg["alive"] or reg["holder_session"] is not None:
            return  # the instructor looks first; the agent is down; someone's session (the instructor's) holds it
        booked = self._booked()
        first = next((w for w in self.waiting if w.state == "waiting"
                      and (booked is None or w.owner == booked.owner)), None)
        if first is None:
            return
        held = [x for x in self.lab.live() if not x.mirror and x.owner == first.owner.owner]
        why = rules.over_cap(len(held), self.lab.settings.max_sessions_per_client)
        if why is not None:
            with self._redis():
                self.r.lrem(self._q, 1, first.id)
            self._save(first, "expired", why)
            return
        try:
            await self._grant(first, booked, queued=True)
        except SessionStateError:
            return  # not now (the rig taken meanwhile, the server full): called again at the next tick
        except LabError as exc:
            with self._redis():
                taken = self.r.get(wire.rig_key(self.rig_id, "holder")) or self.r.get(self._turn)
            if taken:
                return  # someone opened the rig meanwhile: called again when it is free
            first.reason = str(getattr(exc, "detail", exc))
            self._save(first)
            with self._redis():  # not opened again every half second: the instructor looks first
                self.r.set(self._flag, rules.could_not_open("rig", first.reason))

    async def _grant(self, t: AgentTicket, booked: Booking | None, queued: bool) -> Session | None:
        """Claim the turn, open the session here, and give the ticket its token (None: the turn is taken)."""
        with self._redis():
            if not self.r.set(self._turn, t.id, nx=True, px=int(CLAIM_TTL_S * 1000)):
                return None
            if queued and not self.r.lrem(self._q, 1, t.id):  # it left the queue meanwhile
                wire.release(self.r, self._turn, t.id)
                return None
        try:
            reg = self.broker.rig(self.rig_id)
            backend = "quanser" if reg is not None and reg["kind"] == "quanser" else "sim"
            s = await self.lab.create(backend, "long", True, t.owner.owner, rig=self.rig_id)
        except BaseException:
            with self._redis():
                if queued:
                    self.r.lpush(self._q, t.id)  # its place kept
                wire.release(self.r, self._turn, t.id)
            raise
        t.session_id, t.token, t.called_wall_s = s.id, s.token, self.clock.wall()
        t.slot_end_wall_s = t.called_wall_s + rules.slot_length(self.lab.bookings, self.rig_id, t.owner, self.slot_s,
                                                          booked, t.called_wall_s)
        self._save(t, "granted", "")
        with self._redis():
            self.r.pexpire(self._turn, int(wire.HOLD_TTL_S * 1000))  # from now kept by the session's beat
        self.broker.turns[s.id] = self._turn
        return s

    async def _end(self, t: AgentTicket, s: Session, state: str, reason: str) -> None:
        """Make the rig ready (the hand-over), close the session, and say how the turn ended."""
        self._ending.add(t.id)
        try:
            if s.state is not State.CLOSED:
                with self._redis():
                    self.r.set(self._readying, "1", px=60_000)
                try:
                    await rules.hand_over(s, self.clock)
                finally:
                    with contextlib.suppress(redis.RedisError):
                        self.r.delete(self._readying)
                await self.lab.close(s, ticketed=False)
            self._closed(t, s, state, reason)
        finally:
            self._ending.discard(t.id)

    def _closed(self, t: AgentTicket, s: Session, state: str, reason: str) -> None:
        self._save(t, state, reason)  # first: the turn's key gone before would read as a lost web server
        self.broker.turns.pop(s.id, None)
        self.presence.forget(t.id)
        why = rules.serious(s)
        with self._redis():
            wire.release(self.r, self._turn, t.id)
            self.r.delete(self._seen(t.id))
            if why:
                self.r.set(self._flag, why, nx=True)

    def _booked(self) -> Booking | None:
        return self.lab.bookings.now(self.rig_id, self.clock.wall())


def _text(raw: Any) -> str:
    return raw.decode() if isinstance(raw, bytes) else str(raw)
