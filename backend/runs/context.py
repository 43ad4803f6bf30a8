"""What a plan may do to its session: command the rig, wait in the session's clock, cut exact windows.

Every wait is measured in the session's own clock (its samples), never the
server's: a loaded server only makes a run later, never its windows wrong.
A trip, a closed session or an abort ends the run at the next wait.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from gantry_core import GantryError
from gantry_core.twin.runs import check_window, cut_window

from ..clock import Clock
from ..errors import LabError, SessionStateError
from .port import RunSession, State

POLL_S = 0.02
DRIVES = {"sine": "sine", "regulate": "regulate", "track": "track", "move": "move", "release": "free_swing",
          "balance": "balance",
          "free_swing": "free_swing"}
REST_WAIT_S = 90.0  # how long a move waits for a swinging pendulum to calm (the coupled mode: tau ~6 s)
CLOCK_STALL_S = 10.0  # wall seconds without a new sample from the rig: its stream has stopped, the run fails


class RunInterruptedError(Exception):
    """The rig stopped (a trip, the session closed): nothing is measured from a partial window."""


class RunFailedError(Exception):
    """The rig refused a step, or the data cannot give a measurement; the reason says which."""


def _reason(exc: LabError) -> str:
    d = exc.detail
    if isinstance(d, list) and d and isinstance(d[0], dict):
        return str(d[0].get("msg", d))
    return str(d)


class RunContext:
    def __init__(self, session: RunSession, on_progress: Callable[[float], None], on_save: Callable[[], None],
                 on_step: Callable[[str], None] = lambda _: None, clock: Clock | None = None) -> None:
        self.s = session
        self.clock = clock or session.clock  # the polls' and the stalled-stream check's (the waits are in samples)
        self.rate = float(session.describe()["sample_rate_hz"])
        self._progress = on_progress
        self.save = on_save  # persist what is measured so far (each point of a sweep)
        self.driving: str | None = None  # the mode the run set and is measuring: anything else interrupts it
        self.notes: list[str] = []
        self._on_step = on_step
        self._step = ""
        self.stage = ""  # where in a longer run the steps are (a sweep's point and frequency), told before each
        self.step = "starting"  # what the run is doing: told to the run's readers, named if it fails or overruns
        self._clock = (self.t_s, self.clock.now())  # the session's clock when it last moved, and when that was

    @property
    def step(self) -> str:
        return self._step

    @step.setter
    def step(self, what: str) -> None:
        self._step = f"{self.stage}: {what}" if self.stage else what
        self._on_step(self._step)

    @property
    def twin(self) -> bool:
        return self.s.backend == "sim"

    @property
    def t_s(self) -> float:
        """The session's clock as its samples tell it: every sample up to t_s is in the rolling window."""
        return self.s.t_samples_s

    def _clock_moving(self) -> None:
        """RunFailedError when the rig's samples have stopped arriving (not its trip: that is check's)."""
        t, now = self.t_s, self.clock.now()
        if t != self._clock[0] or (self.s.describe().get("hold") or {}).get("held"):  # a held twin's clock stops
            self._clock = (t, now)
        elif now - self._clock[1] > CLOCK_STALL_S:
            raise RunFailedError(f"no samples from the rig for {now - self._clock[1]:.0f} s (its clock stopped at "
                                 f"t = {t:.3f} s while {self.step}): nothing is measured without them")

    def progress(self, p: float) -> None:
        self._progress(min(1.0, max(0.0, p)))

    def check(self) -> None:
        if self.s.state in (State.TRIPPED, State.CLOSED):
            last = next((e for e in reversed(self.s.events) if e.get("kind") not in ("centred", "voltage_saturation")),
                        None)
            why = f"{last['kind']}: {last.get('detail', '')}" if last else f"the session is {self.s.state.value}"
            raise RunInterruptedError(f"the rig stopped the motor ({why})")
        mode = self.s.describe()["mode"]
        if self.driving and mode != self.driving:
            what = "the motor was stopped" if mode == "off" else f"another command ({mode}) took over"
            raise RunInterruptedError(f"{what} during the run: nothing is measured from a partial window")

    async def command(self, **cmd: Any) -> dict[str, Any]:
        self.check()
        try:
            reply = await self.s.command(cmd)
            if cmd["type"] in DRIVES:
                self.driving = DRIVES[cmd["type"]]
            return reply
        except SessionStateError as exc:
            self.check()
            raise RunFailedError(f"the rig refused '{cmd['type']}': {exc}") from None
        except LabError as exc:
            raise RunFailedError(f"the rig refused '{cmd['type']}': {_reason(exc)}") from None

    async def until(self, t_s: float) -> None:
        """Until the session's samples reach t_s (they are then all in the rolling window)."""
        while self.t_s < t_s:
            self.check()
            self._clock_moving()
            await self.clock.sleep(POLL_S)

    async def wait_for(self, done: Callable[[], bool], within_s: float, what: str) -> None:
        """Until done(), checked every 20 ms; RunFailedError after within_s of the session's clock."""
        end = self.t_s + within_s
        while not done():
            self.check()
            self._clock_moving()
            if self.t_s > end:
                raise RunFailedError(f"{what} did not happen within {within_s:g} s")
            await self.clock.sleep(POLL_S)

    def window(self, t0: float, duration_s: float) -> np.ndarray:
        """Every sample from t0 (the stimulus) for duration_s, time from t0; RunFailedError if any is missing."""
        rows = cut_window(self.s.rows_between(t0 - 0.01, t0 + duration_s), t0, duration_s, self.rate)
        gap = self.s.gap_in(t0, t0 + duration_s)
        if gap:
            raise RunFailedError(f"samples from {gap[0]:.3f} to {gap[1]:.3f} s were lost on the way to the server: "
                            "nothing is measured from a window with a gap")
        try:
            check_window(rows[:, 0], duration_s, self.rate)
        except GantryError as exc:
            raise RunFailedError(str(exc)) from None
        return rows

    # ---- steps that several plans share ------------------------------------------------------

    async def response(self, reply: dict[str, Any], length_s: float, run: dict[str, Any], p0: float = 0.0,
                       p1: float = 1.0) -> tuple[float, list[float], np.ndarray]:
        """From the stimulus the rig named in its reply, length_s of the response: (t0, the state just after
        the stimulus, the window); the motor is off when it returns."""
        t0, x0 = float(reply["t_applied_s"]), list(reply["state_applied"])
        self.step = f"recording the response from t = {t0:.3f} s for {length_s:g} s"
        if run["t_stimulus_s"] is None:  # a sweep's is its first sine's
            run["t_stimulus_s"] = t0
        while self.t_s < t0 + length_s:
            self.progress(p0 + (p1 - p0) * (self.t_s - t0) / length_s)
            await self.until(min(t0 + length_s, self.t_s + 0.5))
        await self.motor_off()
        return t0, x0, self.window(t0, length_s)

    async def move(self, to_m: float | None = None) -> dict[str, Any]:
        """Gently to mid-track (or to_m) with the pendulum at rest: the rig switches the motor off there."""
        self.driving = None  # the rig switches the motor off itself when the cart is there
        self.step = "re-centring the cart"
        cmd = {"type": "centre", **({"to_m": to_m} if to_m is not None else {})}
        end = self.t_s + REST_WAIT_S
        while True:  # a swinging pendulum can make the move unsafe: the rig says so, and we wait for it to calm
            self.check()
            try:
                reply = await self.s.command(cmd)
                break
            except SessionStateError as exc:
                if "cannot be moved from here" not in str(exc) or self.t_s > end:
                    self.check()
                    raise RunFailedError(f"the rig refused 'centre': {exc}") from None
            except LabError as exc:
                raise RunFailedError(f"the rig refused 'centre': {_reason(exc)}") from None
            await self.until(self.t_s + 1.0)
        await self.wait_for(lambda: self.s.describe()["mode"] == "off", 60.0, "the cart coming to rest")
        return reply

    async def at_rest(self, within_s: float = 20.0, still_rad: float = math.radians(0.2)) -> None:
        """The pendulum still (alpha within +/-0.2 deg, about two encoder counts, for 1 s), e.g. regulated."""
        def still() -> bool:
            rows = self.s.rows_between(self.t_s - 1.0, self.t_s)
            return rows.shape[0] >= 0.9 * self.rate and float(np.ptp(rows[:, 2])) <= 2 * still_rad
        self.step = "waiting for the pendulum to come to rest"
        await self.wait_for(still, within_s, "the pendulum coming to rest")

    async def compute(self, what: str, fn: Callable[..., Any], *args: Any) -> Any:
        """fn(*args) in a worker thread (the twin's predictions), named for the reason if the run overruns."""
        self.step = what
        return await asyncio.to_thread(fn, *args)

    async def motor_off(self) -> None:
        """Stop, whatever the session last said its mode was: a command cut off in flight (the run's budget, an
        abort) reached the rig, but neither its reply nor the rig's next state has reached us yet, so "off" may
        be stale (CI saw a run fail on its budget and leave the rig regulating). A stop when off is harmless."""
        self.driving = None
        if self.s.state is not State.CLOSED:
            with contextlib.suppress(LabError):
                await self.s.command({"type": "stop"})
