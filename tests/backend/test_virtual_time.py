"""The domain on a virtual clock (backend/clock.py): the rate limit, bookings and a run's stalled-stream check
lapse exactly when their time says, in no wall time."""

from __future__ import annotations

import asyncio
import contextvars
from pathlib import Path
from typing import Any

import pytest

from backend.clock import VirtualClock
from backend.lab.bookings import Bookings
from backend.lab.limits import SOURCE
from backend.lab.people import SCRYPT_PER_SOURCE_S, SCRYPT_SOURCE_BURST, People, Principal
from backend.lab.session import State
from backend.runs.context import CLOCK_STALL_S, RunContext, RunFailedError

KEY = "virtual-time-instructor-key-0123456789"


def test_the_instructor_key_checks_refill_at_their_rate_on_the_peoples_clock(tmp_path: Path) -> None:
    """A source that floods wrong keys spends its own checks (a burst, then one a second); another source's
    key is checked at once whatever that flood does (#31: limits per source)."""
    clock = VirtualClock()
    people = People(tmp_path / "people.sqlite3", instructor_key=KEY, clock=clock)

    def from_(source: str, token: str) -> bool:
        return contextvars.copy_context().run(lambda: (SOURCE.set(source), people.is_instructor(token))[1])

    for i in range(SCRYPT_SOURCE_BURST + 5):  # the flood spends this source's burst, then is refused unchecked
        assert from_("10.0.0.9", f"guess-{i}") is False
    assert from_("10.0.0.9", KEY) is False  # refused unchecked: no check left for this source
    assert from_("10.0.0.1", KEY) is True  # the instructor's own machine: checked at once
    people._known_keys.clear()  # the next check of the right key is a real one again
    asyncio.run(clock.advance(0.5 / SCRYPT_PER_SOURCE_S))
    assert from_("10.0.0.9", KEY) is False  # half a check's worth of time: still none
    asyncio.run(clock.advance(1.0 / SCRYPT_PER_SOURCE_S))
    assert from_("10.0.0.9", KEY) is True  # a check's worth more: the key is checked, and passes


def test_a_booking_holds_its_rig_from_its_start_to_its_end_on_the_bookings_clock(tmp_path: Path) -> None:
    clock = VirtualClock(start_wall_s=1_800_000_000.0)
    bookings = Bookings(tmp_path / "bookings.sqlite3", clock=clock)
    hal = Principal("student", "s-hal", "Hal")
    b = bookings.add("q1", hal, clock.wall() + 1200.0, clock.wall() + 2400.0)  # in 20 min, for 20 min
    assert bookings.now("q1") is None and bookings.list("q1") == [b]
    assert bookings.next_start("q1", Principal("student", "s-jo", "Jo")) == b.start
    asyncio.run(clock.advance(1200.0))
    assert bookings.now("q1") == b  # from its first second
    asyncio.run(clock.advance(1199.0))
    assert bookings.now("q1") == b
    asyncio.run(clock.advance(1.0))
    assert bookings.now("q1") is None and bookings.list("q1") == []  # ended: listed no more


class StillSession:
    """A session whose rig's samples stopped arriving at t = 2 s (its stream cut off)."""

    state = State.IDLE
    events: list[dict[str, Any]] = []  # noqa: RUF012 - read only
    t_samples_s = 2.0

    def describe(self) -> dict[str, Any]:
        return {"sample_rate_hz": 1000.0, "mode": "off"}


@pytest.mark.parametrize("wait", ["until", "wait_for"])
def test_a_run_whose_samples_stop_fails_after_the_stall_time_on_the_runs_clock(wait: str) -> None:
    clock = VirtualClock(autojump=True)
    ctx = RunContext(StillSession(), lambda _: None, lambda: None, clock=clock)  # type: ignore[arg-type]

    async def run() -> None:
        if wait == "until":
            await ctx.until(5.0)
        else:
            await ctx.wait_for(lambda: False, 60.0, "the pendulum coming to rest")

    with pytest.raises(RunFailedError, match=r"no samples from the rig for 10 s \(its clock stopped at t = 2\.000 s"):
        asyncio.run(run())
    # the first 20 ms poll past the stall time: 500 virtual polls, not ten seconds of the wall's
    assert CLOCK_STALL_S < clock.now() <= CLOCK_STALL_S + 0.05
