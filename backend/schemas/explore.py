"""Wire models of the design explorer: a map of designs, and auto-tune."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from gantry_core.explore import MAX_CELLS

from .common import Complex, PoleIn, Strict

AxisName = Literal["zeta", "omega_n_rad_s", "extra_scale"]
MetricName = Literal["settling_time_s", "alpha_settling_time_s", "peak_voltage_v", "chatter_v", "max_travel_m",
                     "x_overshoot_pct", "peak_alpha_deg"]


class AxisIn(Strict):
    param: AxisName
    lo: float = Field(gt=0, le=100)
    hi: float = Field(gt=0, le=100)
    count: int = Field(ge=2, le=100)

    @model_validator(mode="after")
    def _ordered(self) -> AxisIn:
        if self.lo >= self.hi:
            raise ValueError(f"lo ({self.lo}) must be below hi ({self.hi})")
        if self.param == "zeta" and self.hi > 1:
            raise ValueError(f"zeta's axis must stay at or below 1, got hi = {self.hi}")
        return self


class BaseDesignIn(Strict):
    """The design the map varies: the dominant pair and the extra poles' pattern (default: Table 5 or Table 8)."""

    zeta: float | None = Field(None, gt=0, le=1)
    omega_n_rad_s: float | None = Field(None, gt=0, le=100)
    extra_poles: list[PoleIn] | None = Field(None, min_length=2, max_length=3)
    extra_scale: float = Field(1.0, gt=0, le=20)


class ConstraintsIn(Strict):
    v_margin: float = Field(0.9, gt=0, le=1, description="peak |V| at most this share of v_max")
    chatter_v: float = Field(0.5, gt=0, le=10, description="voltage rms at rest (last 2 s) at most this")
    overshoot_pct: float = Field(5.0, gt=0, le=100, description="the cart's overshoot of the 0.5 m move")


class ExploreIn(Strict):
    controller: Literal["regulator", "integral"]
    x: AxisIn
    y: AxisIn
    base: BaseDesignIn = Field(default_factory=BaseDesignIn)
    constraints: ConstraintsIn = Field(default_factory=ConstraintsIn)
    metric: MetricName = "settling_time_s"

    @model_validator(mode="after")
    def _grid(self) -> ExploreIn:
        if self.x.param == self.y.param:
            raise ValueError(f"x and y must be different parameters, both are {self.x.param}")
        if self.x.count * self.y.count > MAX_CELLS:
            raise ValueError(f"x.count x y.count = {self.x.count * self.y.count} cells is more than the cap of "
                             f"{MAX_CELLS} cells (50 x 50)")
        return self


class TuneIn(Strict):
    controller: Literal["regulator", "integral"]
    base: BaseDesignIn = Field(default_factory=BaseDesignIn)
    constraints: ConstraintsIn = Field(default_factory=ConstraintsIn)


class EvaluatedOut(Strict):
    zeta: float
    omega_n_rad_s: float
    extra_scale: float
    poles: list[Complex]
    K: list[float]
    metrics: dict[str, float | None]
    broken: list[str]
    feasible: bool


class TuneOut(Strict):
    controller: str
    best: EvaluatedOut | None
    limited_by: str
    explanation: str
    faster_broken: dict[str, int]
    runs: int
    elapsed_s: float
