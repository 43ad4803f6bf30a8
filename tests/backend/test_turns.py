"""The board's queue (backend/lab/queue/board.py) in virtual time: a turn that passes on when its holder is gone, the
grace that keeps it for a reload, the call that expires, the slot; a lab of stand-ins, no rig process."""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Awaitable, Callable
from types import SimpleNamespace
from typing import Any

import pytest

from backend.clock import VirtualClock
from backend.errors import SessionStateError
from backend.lab.people import Principal
from backend.lab.queue.board import Turns
from backend.lab.queue.rules import AgentTicket, BoardTicket, turn_over
from backend.lab.session import State

ADA, BOB, CY = (Principal("student", n.lower(), n) for n in ("Ada", "Bob", "Cy"))
SLOT_S, TIMEOUT_S, GRACE_S = 1200.0, 60.0, 60.0


class FakeSession:
    """What the queue reads of a session: its state, the operator's connections and signs, its events."""

    ids = itertools.count(1)

    def __init__(self, owner: str) -> None:
        self.id, self.token, self.owner = f"s{next(self.ids)}", f"token-{owner}", owner
        self.state, self.on_board, self.operated = State.IDLE, True, False
        self.operator_sockets, self.last_activity = 0, 0.0
        self.events: list[dict[str, Any]] = []
        self.events_seen = 0
        self.commands: list[str] = []

    async def command(self, cmd: dict[str, Any]) -> dict[str, Any]:
        self.commands.append(cmd["type"])
        return {}

    def describe(self) -> dict[str, Any]:
        return {"commissioned": False}  # no centring move: the hand-over is the stop alone

    def connect(self) -> None:
        self.operator_sockets += 1
        self.operated = True

    def disconnect(self) -> None:
        self.operator_sockets -= 1

    def beat(self) -> None:
        self.last_activity += 1.0  # a heartbeat or a command: the mark moves (its clock is not the queue's)


class FakeLab:
    def __init__(self) -> None:
        self.made: list[FakeSession] = []
        self.runs = SimpleNamespace(active={})
        self.settings = SimpleNamespace(max_sessions_per_client=4)

    def live(self) -> list[FakeSession]:
        return [s for s in self.made if s.state is not State.CLOSED]

    async def create(self, backend: str, pendulum: str, cart_weight: bool, owner: str) -> FakeSession:
        s = FakeSession(owner)
        self.made.append(s)
        return s

    async def close(self, s: FakeSession, ticketed: bool = True) -> None:
        s.state = State.CLOSED


def queue() -> tuple[Turns, FakeLab, VirtualClock]:
    clock, lab = VirtualClock(), FakeLab()
    return Turns(lab, "board", SLOT_S, TIMEOUT_S, grace_s=GRACE_S, clock=clock), lab, clock  # type: ignore[arg-type]


async def run_for(turns: Turns, clock: VirtualClock, seconds: float,
                  each: Callable[[], Awaitable[None] | None] | None = None) -> None:
    """The queue's clock: a tick every half second of virtual time (as Lab._tick_turns runs it)."""
    for _ in range(round(seconds / 0.5)):
        await clock.advance(0.5)
        if each is not None:
            got = each()
            if got is not None:
                await got
        await turns.advance()


def test_taking_a_free_rig_gives_a_granted_ticket_with_its_token_and_the_time_left() -> None:
    async def go() -> None:
        turns, _, clock = queue()
        t, s = await turns.take_now(ADA)
        assert t.state == "granted" and t.session is s and turns.holder is t
        await clock.advance(100.0)
        v = turns.view(t, ADA)
        assert (v["state"], v["operator_token"], v["session_id"]) == ("granted", s.token, s.id)
        assert v["slot_left_s"] == pytest.approx(SLOT_S - 100.0, abs=0.05)
        assert turns.view(t, BOB)["operator_token"] is None  # another student sees the turn, not the token
        with pytest.raises(SessionStateError, match="join the queue"):
            await turns.take_now(BOB)
    asyncio.run(go())


def test_a_holder_gone_past_the_grace_loses_the_turn_and_the_next_student_is_called() -> None:
    async def go() -> None:
        turns, lab, clock = queue()
        a, sa = await turns.take_now(ADA)
        sa.connect()
        b = await turns.join(BOB)
        await run_for(turns, clock, 30.0)
        sa.disconnect()  # Ada closed her tab: no operator connection, no heartbeat from now
        gone_at = clock.now()
        passed: list[float] = []
        await run_for(turns, clock, GRACE_S + 5.0, lambda: None if passed or b.state != "granted"
                      else passed.append(clock.now()))
        assert a.state == "expired" and "gone for 60 s" in a.reason and sa.state is State.CLOSED
        assert sa.commands[:1] == ["stop"]  # the hand-over: the motor stopped before the session closed
        assert b.state == "granted" and b.session is not None and b.session is not sa
        # on the tick after the grace: at most half a second late
        assert passed[0] - gone_at == pytest.approx(GRACE_S + 0.5, abs=0.51)
        assert turns.flag == "" and turns.state() == "in_use"
        assert lab.live() == [b.session]
    asyncio.run(go())


def test_back_within_the_grace_by_a_reload_or_a_new_tab_the_turn_is_still_theirs() -> None:
    async def go() -> None:
        turns, _, clock = queue()
        a, sa = await turns.take_now(ADA)
        sa.connect()
        b = await turns.join(BOB)
        sa.disconnect()  # a reload: the old page's socket closes ...
        await run_for(turns, clock, GRACE_S - 5.0)
        sa.connect()  # ... and the new tab connects 55 s later
        await run_for(turns, clock, 3 * GRACE_S)
        assert a.state == "granted" and b.state == "waiting" and turns.holder is a
        sa.disconnect()  # heartbeats alone (an HTTP script, no socket) keep it too
        await run_for(turns, clock, 3 * GRACE_S, sa.beat)
        assert a.state == "granted"
        await run_for(turns, clock, GRACE_S + 1.0)  # then nothing at all: gone
        assert a.state == "expired" and b.state == "granted"
    asyncio.run(go())


def test_a_called_student_who_never_shows_loses_the_turn_after_the_call_timeout_not_the_grace() -> None:
    async def go() -> None:
        turns, _, clock = queue()
        a, sa = await turns.take_now(ADA)
        sa.connect()
        b, c = await turns.join(BOB), await turns.join(CY)
        await turns.leave(a)
        assert a.state == "done" and b.state == "granted" and c.state == "waiting"
        assert turns.view(c, CY)["watch_session_id"] == b.session.id  # type: ignore[union-attr]
        called, lost = clock.now(), []
        await run_for(turns, clock, TIMEOUT_S + 2.0, lambda: None if lost or b.state == "granted"
                      else lost.append(clock.now() - 0.5))  # seen a tick after the tick that ended it
        assert b.state == "expired" and f"within {TIMEOUT_S:g} s of the call" in b.reason
        assert TIMEOUT_S < lost[0] - called <= TIMEOUT_S + 0.5
        assert c.state == "granted"
    asyncio.run(go())


def test_a_present_holders_slot_ends_on_time_and_the_queue_moves_on() -> None:
    async def go() -> None:
        turns, _, clock = queue()
        a, sa = await turns.take_now(ADA)
        sa.connect()
        b = await turns.join(BOB)
        await run_for(turns, clock, SLOT_S - 1.0)
        assert a.state == "granted" and turns.view(b, BOB)["wait_s"] == pytest.approx(1.0, abs=0.05)
        await run_for(turns, clock, 1.0)
        assert a.state == "done" and "slot is over" in a.reason and b.state == "granted"
    asyncio.run(go())


@pytest.mark.parametrize("clock", ["mono", "wall"], ids=["board's ticket", "agent's ticket"])
@pytest.mark.parametrize(("operated", "seen_ago_s", "called_ago_s", "slot_left_s", "want"), [
    (True, 59.0, 500.0, 10.0, None),
    (True, 61.0, 500.0, 10.0, "expired"),
    (False, None, 59.0, 10.0, None),
    (False, None, 61.0, 10.0, "expired"),
    (True, 1.0, 500.0, 0.0, "done"),
], ids=["present-within-grace", "gone-past-grace", "called-not-yet-late", "called-never-came", "slot-over"])
def test_the_one_rule_of_both_queues(operated: bool, seen_ago_s: float | None, called_ago_s: float,
                                     slot_left_s: float, want: str | None, clock: str) -> None:
    now = 1000.0
    seen = None if seen_ago_s is None else now - seen_ago_s
    t = (BoardTicket("t", ADA, "granted", created_mono_s=0.0, called_mono_s=now - called_ago_s,
                     slot_end_mono_s=now + slot_left_s, seen_mono_s=seen) if clock == "mono" else
         AgentTicket("t", ADA, "granted", created_wall_s=0.0, called_wall_s=now - called_ago_s,
                     slot_end_wall_s=now + slot_left_s, seen_wall_s=seen))
    got = turn_over(t, now, None, operated, TIMEOUT_S, GRACE_S)
    assert (got[0] if got else None) == want
