"""A twin that waits for its student: when its operator is lost while the motor is driven, the twin holds.

On a real rig a lost operator must stop the motor: nobody is watching a cart that can hit its stops. On the
twin nothing can be hurt, and a reload or a dropped Wi-Fi in the middle of a run would otherwise trip it (the
run lost, Reset, K computed again). So the twin's clock stops between two samples and everything holds
where it is: the pendulum mid-swing, the law, the filter's state, the run. No sample is made while it
holds, so nothing is measured across the pause; the operator's return within the grace resumes it at the
next sample, exactly as if there had been no pause (the twin's physics does not know there was one). Past
the grace the twin trips as a board does (operator_lost, motor off). A board never holds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from ..clock import REAL, Clock
from ..plants import Plant
from .mailbox import Mailbox
from .states import State
from .watch import Liveness, ServerWatch

HOLD_GRACE_S = 60.0  # how long a twin waits for its operator before it trips as a board does


@runtime_checkable
class Holdable(Protocol):
    """A plant whose clock can stop (the twin): no sample is due while it holds, and its pacing resumes from
    where it stopped (not catching up the pause)."""

    def hold(self) -> None: ...

    def resume(self) -> None: ...


@dataclass
class OperatorHold:
    """Whether the twin holds for a lost operator now, since when (``clock.now()``), why; and its history."""

    grace_s: float = HOLD_GRACE_S
    clock: Clock = REAL
    since_mono_s: float | None = None
    since_t_s: float = 0.0  # the session's clock at the hold (the last sample before it)
    why: str = ""
    count: int = 0
    total_s: float = 0.0

    @property
    def held(self) -> bool:
        return self.since_mono_s is not None

    def begin(self, why: str, t_s: float) -> None:
        self.since_mono_s, self.since_t_s, self.why = self.clock.now(), t_s, why
        self.count += 1

    def end(self) -> float:
        """The hold is over: how long it lasted (wall seconds)."""
        if self.since_mono_s is None:
            return 0.0
        held_s = max(0.0, self.clock.now() - self.since_mono_s)
        self.since_mono_s, self.why = None, ""
        self.total_s += held_s
        return held_s

    def expired(self) -> bool:
        return self.since_mono_s is not None and self.clock.now() - self.since_mono_s > self.grace_s

    def describe(self) -> dict[str, Any]:
        left = None if self.since_mono_s is None else max(0.0, self.grace_s - (self.clock.now() - self.since_mono_s))
        return {"held": self.held, "why": self.why or None, "since_t_s": self.since_t_s if self.held else None,
                "grace_s": self.grace_s, "grace_left_s": left, "count": self.count, "total_s": self.total_s}

    def begin_text(self) -> str:
        return (f"{self.why}: the twin holds (its clock stopped, nothing measured) and resumes when the operator is "
                f"back, within {self.grace_s:g} s")


class HeldLoop(Protocol):
    """What a hold reads and does of the loop it stops (``loop.RigSession``)."""

    hold: OperatorHold | None
    plant: Plant
    live: Liveness
    server: ServerWatch
    clock: Clock
    state: State
    t_s: float
    _commands: Mailbox

    def _event(self, kind: str, detail: str = "", **extra: Any) -> None: ...
    def _trip(self, kind: str, detail: str) -> None: ...
    def publish(self, msg: dict[str, Any]) -> None: ...
    def describe(self) -> dict[str, Any]: ...


def begin_hold(s: HeldLoop) -> None:
    """The twin's operator is lost: its clock stops after this sample (the loop holds until they are back)."""
    assert s.hold is not None
    s.hold.begin(s.live.lost(s.clock.now()), s.t_s)
    s.plant.hold()  # type: ignore[attr-defined]
    s._event("held", s.hold.begin_text())
    s.publish({"type": "state", **s.describe()})


def holding(s: HeldLoop) -> float:
    """One turn of the loop while the twin holds: commands, then resume, trip or wait 5 ms. The hold's
    length (wall seconds) when it ends, else 0."""
    assert s.hold is not None
    s._commands.run_pending()
    now = s.clock.now()
    lost, gone = s.live.lost(now), s.server.lost(now)
    if s.state is State.RUNNING and lost and not gone and not s.hold.expired():
        time.sleep(0.005)
        return 0.0
    held_s = s.hold.end()
    s.plant.resume()  # type: ignore[attr-defined]
    if s.state is not State.RUNNING:  # stopped, reset or closed meanwhile: nothing to hold for
        s._event("resumed", f"the motor was stopped after {held_s:.1f} s held; the twin's clock goes on")
    elif gone:
        s._trip("server_lost", f"{gone} while the twin held; motor cut to 0 V")
    elif lost:
        s._trip("operator_lost", f"{lost}; the twin held {held_s:.0f} s for its operator, who did not "
                                    "come back: motor cut to 0 V")
    else:
        s._event("resumed", f"the operator is back after {held_s:.1f} s: the twin goes on where it held")
    s.publish({"type": "state", **s.describe()})
    return held_s
