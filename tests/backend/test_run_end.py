"""A run's end turns the motor off even when its last command was cut off in flight."""

from __future__ import annotations

import asyncio
from pathlib import Path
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


def test_a_commissioning_whose_last_write_is_still_kept_already_opens_the_gate(tmp_path: Path, monkeypatch) -> None:
    """The database busy at a commissioning run's end (CI beside two CPU hogs: the run said passed, the board's
    record said not yet): the run ends from its kept copy, and the board's last commissioning is that copy."""
    import sqlite3

    from backend.runs.manager import RunManager
    from backend.store.runs import RunStore

    store = RunStore(tmp_path / "lab.db")
    manager = RunManager(store, board="q2_usb:0")

    def commissioning(rid: str, passed: bool, at: float, board: str = "q2_usb:0") -> dict[str, Any]:
        return {"id": rid, "session_id": "s", "notebook_id": None, "plan": "commission", "params": {},
                "state": "done", "progress": 1.0, "t_start_s": 0.0, "t_stimulus_s": None, "t_end_s": 30.0,
                "prediction": None, "result": {"passed": passed, "board": board, "checks": []}, "recording_id": None,
                "reason": None, "created_at": at, "backend": "quanser", "rig_params": {}, "step": None}

    def busy(run: dict[str, Any]) -> None:
        raise sqlite3.OperationalError("database is locked")

    async def scenario() -> list[Any]:
        await manager._save(commissioning("old", False, 100.0))  # stored: the loop-timing check had failed
        seen = [(await manager.latest_commission("q2_usb:0") or {}).get("id")]
        monkeypatch.setattr(store, "save", busy)
        await manager._save(commissioning("new", True, 200.0))  # its last write kept, to be tried again
        await manager._save(commissioning("other", True, 300.0, board="q8_usb:0"))  # another board's
        latest = await manager.latest_commission("q2_usb:0")
        return [*seen, "new" in manager.unsaved, latest and (latest["id"], latest["result"]["passed"]),
                (await manager.latest_commission("q8_usb:0") or {}).get("id"), await manager.latest_commission("x")]

    assert asyncio.run(scenario()) == ["old", True, ("new", True), "other", None]
