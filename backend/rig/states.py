"""The session's state machine as data: its states, the moves between them, and the commands each state takes."""

from __future__ import annotations

from enum import StrEnum

__all__ = ["ALLOWED", "BEFORE_COMMISSIONING", "DRIVE", "TRANSITIONS", "State"]


class State(StrEnum):
    IDLE = "idle"  # loop running, motor off
    RUNNING = "running"  # motor driven by a law
    TRIPPED = "tripped"  # a safety stop: motor off until a reset
    CLOSED = "closed"


TRANSITIONS: dict[State, frozenset[State]] = {
    State.IDLE: frozenset({State.RUNNING, State.TRIPPED, State.CLOSED}),
    State.RUNNING: frozenset({State.IDLE, State.TRIPPED, State.CLOSED}),
    State.TRIPPED: frozenset({State.IDLE, State.CLOSED}),
    State.CLOSED: frozenset(),
}
DRIVE = frozenset({"free_swing", "release", "sine", "regulate", "track", "move", "tap", "centre", "pulse", "balance",
                   "raise"})
ALLOWED: dict[State, frozenset[str]] = {
    State.IDLE: DRIVE | {"stop", "reset", "record", "record_stop", "watchdog_test", "commissioned"},
    State.RUNNING: DRIVE | {"stop", "reset", "record", "record_stop", "commissioned"},
    State.TRIPPED: frozenset({"stop", "reset", "record", "record_stop", "commissioned"}),
    State.CLOSED: frozenset(),
}
# what a board takes before it has passed commissioning: open-loop pulses (bounded here) and motor off; a law
# (or a centring, or a sine) on a rig whose motor or encoder is wired the other way drives the cart into a stop
BEFORE_COMMISSIONING = frozenset({"pulse", "free_swing", "stop", "reset", "record", "record_stop", "watchdog_test",
                                  "commissioned"})
