"""Wire models of the analysis of recorded data (free swing, sine test, response metrics)."""

from __future__ import annotations

from pydantic import Field, model_validator

from .common import Strict

MAX_SAMPLES = 2_000_000


class Record(Strict):
    t_s: list[float] = Field(min_length=3, max_length=MAX_SAMPLES)

    @model_validator(mode="after")
    def _same_length(self) -> Record:
        for name in ("alpha_rad", "y", "voltage_v"):
            values = getattr(self, name, None)
            if values is not None and len(values) != len(self.t_s):
                raise ValueError(f"{name} must have as many samples as t_s ({len(self.t_s)}), got {len(values)}")
        return self


class FreeSwingIn(Record):
    alpha_rad: list[float] = Field(max_length=MAX_SAMPLES)


class SineTestIn(Record):
    alpha_rad: list[float] = Field(max_length=MAX_SAMPLES)
    omega_rad_s: float = Field(gt=0, le=1000)
    amplitude_v: float | None = Field(None, gt=0, le=10)
    voltage_v: list[float] | None = Field(None, max_length=MAX_SAMPLES)
    steady_after_s: float | None = None

    @model_validator(mode="after")
    def _reference(self) -> SineTestIn:
        if (self.amplitude_v is None) == (self.voltage_v is None):
            raise ValueError("give exactly one of amplitude_v or voltage_v (the recorded input)")
        return self


class MetricsIn(Record):
    y: list[float] = Field(max_length=MAX_SAMPLES)
    y_final: float | None = None
    band: float = Field(0.02, gt=0, lt=1)
    disturbance_band: float = Field(0.05, gt=0, lt=1)
