"""Wire models of the other labs' design maps and auto-tune (gantry_core.lab_maps)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from .common import Strict

ShaperKind = Literal["none", "zv", "zvd", "ei"]


class LogAxisIn(Strict):
    """A log-spaced axis: count values from lo to hi."""

    lo: float = Field(gt=0)
    hi: float = Field(gt=0)
    count: int = Field(ge=2, le=20)

    @model_validator(mode="after")
    def _ordered(self) -> LogAxisIn:
        if self.lo >= self.hi:
            raise ValueError(f"lo ({self.lo}) must be below hi ({self.hi})")
        return self


class KpAxisIn(LogAxisIn):
    lo: float = Field(10.0, ge=1, le=200, description="the cart loop's proportional gain, V/m")
    hi: float = Field(120.0, ge=1, le=200)
    count: int = Field(8, ge=2, le=20)


class CraneMapIn(Strict):
    """Each shaper at each cart loop's speed (kp, its damping kept as the lab's (30, 8)): the 0.5 m move's sway
    left, its time and voltage on the twin; the best is the fastest move within the sway limit and 90 % of
    the voltage."""

    shapers: list[ShaperKind] = Field(["none", "zv", "zvd", "ei"], min_length=1, max_length=4)
    kp: KpAxisIn = Field(default_factory=KpAxisIn)
    distance_m: float = Field(0.5, ge=0.05, le=0.6)
    sway_limit_deg: float = Field(1.0, gt=0, le=10)

    @model_validator(mode="after")
    def _unique(self) -> CraneMapIn:
        if len(set(self.shapers)) != len(self.shapers):
            raise ValueError(f"shapers: each kind once, got {self.shapers}")
        return self


class QAxisIn(LogAxisIn):
    lo: float = Field(10.0, ge=0.01, le=1e5, description="the LQR's weight on alpha (Q's second entry)")
    hi: float = Field(3000.0, ge=0.01, le=1e5)
    count: int = Field(10, ge=2, le=20)


class RAxisIn(LogAxisIn):
    lo: float = Field(0.002, ge=1e-5, le=100, description="the LQR's weight on the voltage")
    hi: float = Field(2.0, ge=1e-5, le=100)
    count: int = Field(10, ge=2, le=20)


class BalanceMapIn(Strict):
    """The inverted pendulum's LQR at each weight on alpha and each R (the other weights the courseware's: 35 on
    x_c, 0.1 on the rates): a pi/2 rad/s tap on the balanced twin; the best settles soonest with a margin to
    the fall (15 of its 20 deg), to the window (2 cm) and without chatter."""

    q_alpha: QAxisIn = Field(default_factory=QAxisIn)
    R: RAxisIn = Field(default_factory=RAxisIn)


class CellOut(Strict):
    inputs: dict[str, float | str]
    metrics: dict[str, float | None]
    K: list[float]
    feasible: bool
    broken: str


class MapOut(Strict):
    cells: list[CellOut]
    best: CellOut | None = Field(description="auto-tune's answer: the feasible cell with the least metric")
    metric: str
    feasible: int

    @classmethod
    def of(cls, cells: list[Any], best: Any, metric: str) -> MapOut:
        from ..errors import finite

        def out(c: Any) -> CellOut:
            return CellOut(inputs=c.inputs, metrics=finite(c.metrics), K=c.K, feasible=c.feasible, broken=c.broken)
        return cls(cells=[out(c) for c in cells], best=out(best) if best else None, metric=metric,
                   feasible=sum(c.feasible for c in cells))
