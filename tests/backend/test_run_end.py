"""A run's end turns the motor off even when its last command was cut off in flight."""

from __future__ import annotations

import asyncio
from typing import Any

from backend.clock import VirtualClock
from backend.lab.session import State
from backend.runs.context import RunContext


class InFlightSession:
    """A rig that takes each command at once but whose reply, and its next state, have not come back yet: the
    session's copy still says the motor is off."""

    state = State.IDLE
    events: list[dict[str, Any]] = []  # noqa: RUF012 - read only
    t_samples_s = 0.0

    def __init__(self) -> None:
        self.sent: list[str] = []
        self.reached = asyncio.Event()

    def describe(self) -> dict[str, Any]:
        return {"sample_rate_hz": 1000.0, "mode": "off"}

    async def command(self, cmd: dict[str, Any]) -> dict[str, Any]:
        self.sent.append(cmd["type"])
        if cmd["type"] == "stop":
            return {"accepted": "stop", "warnings": [], "session": self.describe()}
        self.reached.set()
        await asyncio.Event().wait()  # the reply never comes before the run is cut off
        raise AssertionError("unreachable")


def test_a_run_cut_off_while_its_regulate_was_in_flight_still_stops_the_motor() -> None:
    """CI saw a tap run fail on its time budget and leave the rig regulating: the budget cancelled the run while
    its "regulate" was on its way, the session still said "off", and the end sent no stop."""
    s = InFlightSession()
    ctx = RunContext(s, lambda _: None, lambda: None, clock=VirtualClock(autojump=True))  # type: ignore[arg-type]

    async def cut_off_then_end() -> None:
        run = asyncio.create_task(ctx.command(type="regulate", K=[0.0, 0.0, 0.0, 0.0]))
        await s.reached.wait()
        run.cancel()
        await asyncio.gather(run, return_exceptions=True)
        await ctx.motor_off()

    asyncio.run(cut_off_then_end())
    assert s.sent == ["regulate", "stop"]


def test_a_closed_sessions_end_sends_nothing() -> None:
    s = InFlightSession()
    s.state = State.CLOSED
    ctx = RunContext(s, lambda _: None, lambda: None, clock=VirtualClock(autojump=True))  # type: ignore[arg-type]
    asyncio.run(ctx.motor_off())
    assert s.sent == []
