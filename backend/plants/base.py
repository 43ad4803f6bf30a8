"""The Plant protocol that the session loop depends on, and nothing else."""

from __future__ import annotations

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
