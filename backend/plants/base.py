"""The Plant protocol that the session loop depends on, and the small capabilities some plants add to it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable


class Sample(NamedTuple):
    """One reading: time since the plant started (s), cart position (m), angle (rad)."""

    t_s: float
    x_m: float
    alpha_rad: float


class PlantError(RuntimeError):
    """The plant failed (board error, watchdog); the motor has been set to 0 V."""


@runtime_checkable
class Plant(Protocol):
    """A rig: the twin or a Quanser board. ``read`` blocks until the next sample is due."""

    kind: str
    sample_rate_hz: float

    def read(self) -> Sample:
        """The next sample, paced at sample_rate_hz."""
        ...

    def write(self, volts: float) -> None:
        """Apply a motor voltage until the next write."""
        ...

    def close(self) -> None:
        """Motor to 0 V and release the rig. Safe to call twice."""
        ...


# What some plants can do beyond the protocol: each a small Protocol, checked once (``Capabilities.of``) when a
# session takes its plant, never probed with hasattr in the loop. The twin taps, releases, holds its cart and
# raises its pendulum by hand, and knows its true state; a board tests its watchdog.


@runtime_checkable
class Tappable(Protocol):
    def tap(self, alpha_dot_rad_s: float) -> None: ...


@runtime_checkable
class Releasable(Protocol):
    def release(self, alpha0_rad: float) -> None: ...


@runtime_checkable
class HoldsCart(Protocol):
    def hold_cart(self, held: bool) -> None: ...


@runtime_checkable
class Raisable(Protocol):
    """The twin's hand that holds its pendulum up (the inverted pendulum's start)."""

    @property
    def held_up(self) -> bool: ...

    def hold_up(self, alpha_rad: float | None, x_m: float | None = None) -> None: ...


@runtime_checkable
class KnowsState(Protocol):
    def state(self) -> tuple[float, float, float, float]: ...


@runtime_checkable
class HasWatchdog(Protocol):
    def watchdog_test(self) -> dict[str, float | bool]: ...


@runtime_checkable
class HasEndStops(Protocol):
    end_stop: int  # the stop the cart hit at the last sample (-1 left, +1 right, 0 none), cleared by the loop


@dataclass(frozen=True)
class Capabilities:
    """A plant's capabilities, each the plant itself or None."""

    tap: Tappable | None = None
    release: Releasable | None = None
    hold_cart: HoldsCart | None = None
    hand: Raisable | None = None
    state: KnowsState | None = None
    watchdog: HasWatchdog | None = None
    end_stops: HasEndStops | None = None

    @classmethod
    def of(cls, plant: object) -> Capabilities:
        return cls(tap=plant if isinstance(plant, Tappable) else None,
                   release=plant if isinstance(plant, Releasable) else None,
                   hold_cart=plant if isinstance(plant, HoldsCart) else None,
                   hand=plant if isinstance(plant, Raisable) else None,
                   state=plant if isinstance(plant, KnowsState) else None,
                   watchdog=plant if isinstance(plant, HasWatchdog) else None,
                   end_stops=plant if isinstance(plant, HasEndStops) else None)

    @property
    def held_up(self) -> bool:
        return self.hand is not None and self.hand.held_up
