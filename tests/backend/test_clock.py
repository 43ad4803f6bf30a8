"""The clock seam: the virtual clock runs sleepers in deadline order, in no wall time."""

from __future__ import annotations

import asyncio
import time

import pytest

from backend.clock import REAL, JumpClock, VirtualClock


def test_virtual_sleepers_wake_in_order_at_their_deadlines() -> None:
    async def main() -> list[tuple[str, float]]:
        clock, woke = VirtualClock(), []

        async def sleeper(name: str, s: float) -> None:
            await clock.sleep(s)
            woke.append((name, clock.now()))

        tasks = [asyncio.create_task(sleeper(n, s)) for n, s in (("b", 2.0), ("a", 1.0), ("c", 1200.0))]
        await asyncio.sleep(0)
        await clock.advance(1.5)
        assert woke == [("a", 1.0)]
        await clock.advance(1200.0)
        await asyncio.gather(*tasks)
        assert clock.now() == 1201.5
        return woke

    t0 = time.monotonic()
    assert asyncio.run(main()) == [("a", 1.0), ("b", 2.0), ("c", 1200.0)]
    assert time.monotonic() - t0 < 1.0  # twenty virtual minutes, no wall time


def test_autojump_runs_a_ticking_loop_for_a_virtual_hour() -> None:
    async def main() -> tuple[int, float, float]:
        clock = VirtualClock(start_wall_s=1000.0, autojump=True)
        ticks = 0
        while clock.now() < 3600.0:
            await clock.sleep(0.5)
            ticks += 1
        return ticks, clock.now(), clock.wall()

    assert asyncio.run(main()) == (7200, 3600.0, 4600.0)


def test_a_cancelled_sleeper_does_not_hold_the_clock() -> None:
    async def main() -> float:
        clock = VirtualClock()
        task = asyncio.create_task(clock.sleep(10.0))
        await asyncio.sleep(0)
        task.cancel()
        await asyncio.sleep(0)
        await clock.advance(1.0)
        return clock.now()

    assert asyncio.run(main()) == 1.0


def test_the_real_clock_is_the_machines() -> None:
    assert abs(REAL.wall() - time.time()) < 1.0
    assert abs(REAL.now() - time.monotonic()) < 1.0


def test_a_jump_clock_keeps_the_machines_pace_and_jumps_both_clocks_on() -> None:
    clock = JumpClock()
    m0, w0 = clock.now() - time.monotonic(), clock.wall() - time.time()
    assert m0 == pytest.approx(0.0, abs=0.05) and w0 == pytest.approx(0.0, abs=0.05)
    clock.jump(600.0)  # a ten-minute slot, at once
    assert clock.now() - time.monotonic() == pytest.approx(600.0, abs=0.05)
    assert clock.wall() - time.time() == pytest.approx(600.0, abs=0.05)
    with pytest.raises(ValueError, match="only moves on"):
        clock.jump(-1.0)
    with pytest.raises(ValueError, match="only moves on"):
        clock.jump(float("nan"))
    assert clock.offset_s == 600.0
