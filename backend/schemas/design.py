"""Wire models of the design API: model, poles, gains, Bode, simulation."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from .common import Complex, IntegralGains, ModelSelector, Number, PoleIn, RegulatorGains, Strict


class ModelOut(Strict):
    params: dict[str, dict[str, float | str]] | None
    A: list[list[float]]
    B: list[list[float]]
    C: list[list[float]]
    D: list[list[float]]
    eigenvalues: list[Complex]
    transfer_function: dict[str, list[float]]
    omega_p_rad_s: float | None
    omega_n_rad_s: float | None
    zeta: float | None


class SpecIn(Strict):
    overshoot_pct: float = Field(ge=0.01, lt=100)
    settling_time_s: float = Field(ge=0.01, le=1000)
    extra_poles: list[PoleIn] = Field(default_factory=list, max_length=10)


class SpecOut(Strict):
    zeta: float
    omega_n_rad_s: float
    poles: list[Complex]


class GainsIn(Strict):
    controller: Literal["regulator", "integral", "balance"] = Field(
        description="balance: the inverted pendulum (SIP), the model about upright; its LQR's Q and R default to "
                    "the courseware's (diag(35, 350, 0.1, 0.1), 0.02) and its model to the cart without its weight")
    method: Literal["place", "lqr"] = "place"
    poles: list[PoleIn] | None = Field(None, max_length=20)
    Q: list[list[Number]] | None = Field(None, max_length=20)
    R: list[list[Number]] | Number | None = None
    model: ModelSelector | None = None

    @model_validator(mode="after")
    def _method_fields(self) -> GainsIn:
        if self.method == "place" and self.poles is None:
            raise ValueError("poles are required for pole placement (or set method to 'lqr' with Q and R)")
        if self.method == "lqr" and (self.Q is None or self.R is None) and self.controller != "balance":
            raise ValueError("method 'lqr' needs Q (n x n) and R (1 x 1)")
        return self


class GainsOut(Strict):
    controller: str
    K: list[float]
    closed_loop_poles: list[Complex]
    warnings: list[str]


class BodeIn(Strict):
    omega_rad_s: list[Annotated[float, Field(ge=1e-3, le=1e5)]] | None = Field(None, min_length=1, max_length=10_000)
    omega_min_rad_s: float | None = Field(None, ge=1e-3, le=1e5)
    omega_max_rad_s: float | None = Field(None, ge=1e-3, le=1e5)
    points: int = Field(400, ge=2, le=10_000)
    output: Literal["x_c", "alpha", "xdot_c", "alphadot"] = "alpha"
    model: ModelSelector | None = None

    @model_validator(mode="after")
    def _grid(self) -> BodeIn:
        if self.omega_rad_s is None and (self.omega_min_rad_s is None) != (self.omega_max_rad_s is None):
            raise ValueError("give both omega_min_rad_s and omega_max_rad_s, or a list omega_rad_s")
        if self.omega_min_rad_s is not None and self.omega_max_rad_s is not None and \
                self.omega_min_rad_s >= self.omega_max_rad_s:
            raise ValueError("omega_min_rad_s must be below omega_max_rad_s")
        return self


class BodeOut(Strict):
    omega_rad_s: list[float]
    magnitude: list[float]
    magnitude_db: list[float]
    phase_deg: list[float]
    omega_n_rad_s: float | None


# ---- simulation -----------------------------------------------------------------------------

class RegulatorIn(Strict):
    type: Literal["regulator"]
    K: RegulatorGains


class IntegralIn(Strict):
    type: Literal["integral"]
    K: IntegralGains
    target_m: float = Field(0.5, ge=-1.0, le=1.0)


class SineIn(Strict):
    type: Literal["sine"]
    amplitude_v: float = Field(ge=0, le=10)
    omega_rad_s: float = Field(gt=0, le=1000)


class FreeSwingIn(Strict):
    type: Literal["free_swing"]
    alpha0_deg: float = Field(15.0, ge=-90, le=90)


ControllerIn = Annotated[RegulatorIn | IntegralIn | SineIn | FreeSwingIn, Field(discriminator="type")]


class TapIn(Strict):
    alpha_dot_rad_s: float = Field(ge=-20, le=20)
    at_s: float = Field(0.0, ge=0)


class StartIn(Strict):
    """Where the run starts: the rig's state when the law is engaged (a run's start_m, mid-window after a centre)."""

    x_m: float = Field(0.0, ge=-1.0, le=1.0, description="cart position from the start position, m (inside the window)")
    alpha_rad: float = Field(0.0, ge=-0.5, le=0.5, description="pendulum angle, rad")
    x_dot_m_s: float = Field(0.0, ge=-2.0, le=2.0, description="cart velocity, m/s")
    alpha_dot_rad_s: float = Field(0.0, ge=-20.0, le=20.0, description="pendulum angular velocity, rad/s")


class ScenarioFields(Strict):
    tap: TapIn | None = None
    start: StartIn | None = Field(None, description="the state the run starts from (default: at rest at x_c = 0); "
                                                    "a regulator holds the cart where it starts, as the rig engages it")
    duration_s: float = Field(10.0, gt=0, le=60)
    plant: Literal["twin", "linear"] = "twin"
    sample_rate_hz: float = Field(1000.0, gt=0, le=10_000)
    output_rate_hz: float = Field(200.0, ge=0.1, le=10_000)
    settling_band: float = Field(0.05, gt=0, lt=1)
    model: ModelSelector | None = None

    @model_validator(mode="after")
    def _rates(self) -> ScenarioFields:
        if self.output_rate_hz > self.sample_rate_hz:
            raise ValueError(f"output_rate_hz ({self.output_rate_hz:g}) must not exceed sample_rate_hz "
                             f"({self.sample_rate_hz:g})")
        if self.sample_rate_hz * self.duration_s < 10:
            raise ValueError("the run must hold at least 10 samples (raise duration_s or sample_rate_hz)")
        return self


class SimulateIn(ScenarioFields):
    controller: ControllerIn
    encoding: Literal["json", "f32"] = Field(
        "json", description="the series as JSON numbers, or 'f32': each a base64 string of little-endian float32 "
                            "(numpy.frombuffer(base64.b64decode(s), '<f4')), a tenth of the bytes and of the time")


class BatchIn(ScenarioFields):
    designs: list[ControllerIn] = Field(min_length=1, max_length=10_000)


class EventOut(Strict):
    kind: str
    t_s: float
    detail: str


# a series: JSON numbers, or (encoding "f32") a base64 string of little-endian float32
Series = list[float] | str


class SimulateOut(Strict):
    t_s: Series
    x_m: Series
    alpha_rad: Series
    voltage_v: Series
    events: list[EventOut]
    metrics: dict[str, float | None]
    metric_notes: dict[str, str]
    metric_definitions: dict[str, str] = Field(description="each settling time's rule; alpha_settling_time_s is "
                                                           "the report's tau_s (within 5 % of the peak)")


class DesignOut(Strict):
    metrics: dict[str, float | None]
    events: list[EventOut]
    feasible: bool


class BatchOut(Strict):
    results: list[DesignOut]
