"""The rules of a rig's queue, once, for the board's queue (``board.py``: in memory, one server) and a rig
agent's (``agent.py``: in Redis, every replica): one holder at a time, a FIFO queue, slots, abandoned turns,
bookings ahead of the queue, the hand-over, a serious trip flagged for the instructor.

A student asks for the rig (``join``) and waits; at the head, when the rig is free and ready, the queue opens
a session for them (they get its operator token through their ticket). A turn ends when the student closes
the session, when the slot is over, when nobody operated it within ``turn_timeout_s`` of being called, or when
its holder has been gone (no operator connection, no heartbeat, no command) for ``grace_s``: a reload or a new
tab within the grace keeps the turn. ``turn_over`` is that rule.

Between two students the rig is made ready in the ending session, before it closes: a benign trip (the
operator lost, the travel window's guard) is reset, the cart is driven back to where the session started
(its encoders are zeroed there, and the next session's travel window is measured from there) and the
pendulum is waited to rest. The server stands in for the operator during that move: it is the gentle,
vetted centring move of the Centre button, inside the rig's own limits, with the watchdog and the server's
heartbeat still in force. A rig that ended in a serious trip (an end stop, the board's watchdog, a plant
error, a stall, a lost rig process) is not moved: it is flagged, and nobody is called until the instructor has
looked at it and cleared it.

The two queues differ in where they keep their state and in their clock: the board's tickets keep the
server's monotonic time (``BoardTicket.slot_end_mono_s``), an agent's the wall's (``AgentTicket.slot_end_wall_s``:
the replicas share no monotonic clock). They reach the lab through a narrow port, ``QueueLab``, which the
lab implements: no queue imports the lab.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from ...broker.replica import Broker
from ...clock import REAL, Clock
from ...errors import LabError, SessionStateError
from ...settings import Settings
from ..bookings import Booking, Bookings
from ..people import Principal
from ..session import Session, State

log = logging.getLogger("gantry.turns")
# a trip that a person should look at before the next student (a shadow-twin residual is a model that does not
# fit this rig: it shows in the events, but it does not stop the queue)
SERIOUS = {"end_stop", "watchdog", "plant_error", "stall", "rig_lost"}
CENTRE_WAIT_S = 20.0
REST_WAIT_S = 20.0
REST_RANGE_RAD = 0.01  # the pendulum at rest: alpha within 0.6 degrees over the last second
# how a turn ends, said the same by both queues
SESSION_ENDED = "the session ended"
STUDENT_ENDED = "the student ended the turn"


class Runs(Protocol):
    @property
    def active(self) -> dict[str, tuple[dict[str, Any], Any]]: ...  # a session's run under way, by session id


class QueueLab(Protocol):
    """The port a queue reaches the lab through (the lab implements it): its settings, its live sessions and
    their runs, and opening and closing a turn's session."""

    @property
    def settings(self) -> Settings: ...
    @property
    def bookings(self) -> Bookings: ...
    @property
    def sessions(self) -> dict[str, Session]: ...
    @property
    def runs(self) -> Runs: ...

    def live(self) -> list[Session]: ...
    def find(self, sid: str) -> Session | None: ...
    async def create(self, backend: str, pendulum: str, cart_weight: bool, owner: str, *,
                     rig: str | None = None) -> Session: ...
    async def close(self, session: Session, ticketed: bool = True) -> None: ...  # ticketed=False: not through a queue


class BrokerLab(QueueLab, Protocol):
    """The port with the broker that reaches the agents' rigs (a rig agent's queue's)."""

    @property
    def broker(self) -> Broker | None: ...


class Times(NamedTuple):
    """A ticket's times, on its queue's clock (seconds)."""

    called_s: float | None
    slot_end_s: float | None
    seen_s: float | None  # the holder last seen (an operator connection, a heartbeat)


@dataclass
class Ticket:
    id: str
    owner: Principal
    state: str = "waiting"  # waiting | granted | expired | done
    reason: str = ""
    session_id: str | None = None  # the turn's session, once granted (an agent's may be another replica's)
    token: str = ""  # its operator token, which the ticket's owner reads
    rig: str = ""

    def times(self) -> Times:
        raise NotImplementedError


@dataclass(kw_only=True)
class BoardTicket(Ticket):
    """A ticket of the board's queue: its times on this server's monotonic clock."""

    created_mono_s: float
    called_mono_s: float | None = None
    slot_end_mono_s: float | None = None
    seen_mono_s: float | None = None
    session: Session | None = None

    def times(self) -> Times:
        return Times(self.called_mono_s, self.slot_end_mono_s, self.seen_mono_s)


@dataclass(kw_only=True)
class AgentTicket(Ticket):
    """A ticket of a rig agent's queue, kept in Redis: its times on the wall's clock (the replicas share it)."""

    created_wall_s: float
    called_wall_s: float | None = None
    slot_end_wall_s: float | None = None
    seen_wall_s: float | None = None

    def times(self) -> Times:
        return Times(self.called_wall_s, self.slot_end_wall_s, self.seen_wall_s)

    def stored(self, rig_id: str) -> str:
        """The ticket as the replicas keep it in Redis (JSON: every replica reads the others' tickets)."""
        return json.dumps({"id": self.id, "owner": [self.owner.kind, self.owner.id, self.owner.name],
                           "created": self.created_wall_s, "state": self.state, "called": self.called_wall_s,
                           "slot_end": self.slot_end_wall_s, "reason": self.reason, "sid": self.session_id,
                           "token": self.token, "rig": rig_id})

    @classmethod
    def parse(cls, raw: str | bytes) -> AgentTicket:
        d = json.loads(raw)
        return cls(d["id"], Principal(*d["owner"]), d["state"], d["reason"], session_id=d["sid"], token=d["token"],
                   rig=d["rig"], created_wall_s=d["created"], called_wall_s=d["called"], slot_end_wall_s=d["slot_end"])

    @classmethod
    def of(cls, t: Ticket) -> AgentTicket:
        if not isinstance(t, cls):
            raise TypeError(f"ticket {t.id} is not a rig agent's")
        return t


class Presence:
    """Is a turn's holder there? An operator connection open, or a sign of them (a heartbeat, a command: the
    session's ``last_activity`` moved) since the last look. A queue looks every tick and keeps when it last saw
    them (the ticket's ``seen_*``); ``turn_over`` ends the turn after the grace."""

    def __init__(self) -> None:
        self._marks: dict[str, float] = {}

    def look(self, tid: str, s: Session) -> bool:
        mark, last = s.last_activity, self._marks.get(tid)
        self._marks[tid] = mark
        return s.operator_sockets > 0 or (last is not None and mark != last)

    def forget(self, tid: str) -> None:
        self._marks.pop(tid, None)


def turn_over(h: Ticket, now_s: float, booked: Booking | None, operated: bool, timeout_s: float,
              grace_s: float) -> tuple[str, str] | None:
    """Why the holder's turn ends now (the ticket's new state and the reason), or None: the rule of both queues.
    ``now_s`` is on the clock of the ticket's times."""
    called_s, slot_end_s, seen_s = h.times()
    if booked is not None and h.owner != booked.owner:
        return "done", f"the rig is booked from now by {booked.owner.name}: the motor was stopped and the session closed"
    if slot_end_s is not None and now_s >= slot_end_s:
        return "done", "the slot is over: the motor was stopped and the session closed"
    if not operated and called_s is not None and now_s - called_s > timeout_s:
        return "expired", (f"nobody operated the rig within {timeout_s:g} s of the call: the turn passed to the next "
                           "student")
    if operated and seen_s is not None and now_s - seen_s > grace_s:
        return "expired", (f"your page was gone for {grace_s:g} s (no operator connection, no heartbeat): the motor "
                           "was stopped and the turn passed to the next student")
    return None


def view(t: Ticket, me: Principal, rig_id: str, position: int, readying: bool, holder: Ticket | None,
         now_s: float, slot_s: float) -> dict[str, Any]:
    """The ticket as ``me`` sees it: its place and wait (the holder's slot left, then a whole slot per ticket
    ahead), the session a waiting student may watch, and the operator token for its owner once granted.
    ``holder`` is the ticket that holds the rig (if granted); ``now_s`` on the tickets' clock."""
    mine = me == t.owner or me.kind == "instructor"
    out: dict[str, Any] = {"ticket": t.id, "rig": rig_id, "state": t.state, "position": position,
                           "reason": t.reason, "session_id": t.session_id, "operator_token": None,
                           "slot_left_s": None, "wait_s": None, "readying": readying and position == 1}
    if t.state == "waiting":
        held = holder is not None and holder.state == "granted"
        end = holder.times().slot_end_s if holder is not None and held else None
        left = max(0.0, end - now_s) if end is not None else 0.0
        out["wait_s"] = round(left + (position - 1) * slot_s, 1)
        out["watch_session_id"] = holder.session_id if holder is not None and held else None
    slot_end_s = t.times().slot_end_s
    if t.state == "granted" and slot_end_s is not None:
        out["slot_left_s"] = round(max(0.0, slot_end_s - now_s), 1)
        if mine:
            out["operator_token"] = t.token
    return out


def over_cap(held: int, cap: int) -> str | None:
    """Why a called student's turn passes on: they hold the most sessions a client may (theirs to close, not
    the instructor's to clear), or None."""
    if held < cap:
        return None
    return f"you already had {held} open session(s) (at most {cap}) when your turn came: it passed to the next student"


def in_use(rig_id: str, waiting: int) -> SessionStateError:
    return SessionStateError(f"the rig is in use ({waiting} waiting): join the queue with POST /api/rigs/{rig_id}/queue")


def refuse_extend(t: Ticket, waiting: int) -> None:
    """A turn is extended only while it holds the rig and nobody waits (409 otherwise)."""
    if t.state != "granted":
        raise SessionStateError("only a turn that holds the rig can be extended")
    if waiting:
        raise SessionStateError(f"{waiting} student(s) wait for this rig: the turn cannot be extended")


def could_not_open(what: str, reason: str) -> str:
    """The flag of a rig whose session would not open: not opened again every half second, the instructor looks."""
    return f"the {what} could not be opened: {reason}"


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
