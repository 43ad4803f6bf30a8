"""Wire models of crane anti-sway: an input shaper for the cart's move, and the twin's move with and without it."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from .common import CartGains, ModelSelector, Strict, check_cart_gains
from .design import EventOut

SWING_RAD_S, ZETA_MAX = (0.5, 50.0), 0.5  # the swings a shaper is designed for, given or derived from a model


def swing_problem(omega_rad_s: float, zeta: float) -> str | None:
    """Why a swing derived from a rig's model is no swing to shape (a given one is bounded by the schema)."""
    if SWING_RAD_S[0] <= omega_rad_s <= SWING_RAD_S[1] and zeta <= ZETA_MAX:
        return None
    return (f"this rig's swing under the cart loop ({omega_rad_s:.3g} rad/s, zeta {zeta:.3g}) is outside what a "
            f"shaper is made for: {SWING_RAD_S[0]:g} to {SWING_RAD_S[1]:g} rad/s, zeta up to {ZETA_MAX:g}")


class MoveShaping(Strict):
    """What a crane move and its shaper take, in the design service and in the run alike."""

    omega_rad_s: float | None = Field(None, ge=SWING_RAD_S[0], le=SWING_RAD_S[1], description="the swing to "
                                      "cancel, rad/s (e.g. a free swing's); default: the model's swing under the "
                                      "cart loop")
    zeta: float | None = Field(None, ge=0, le=ZETA_MAX, description="its damping ratio; default: the model's")
    insensitivity: float = Field(0.05, ge=0.01, le=0.3, description="EI only: the residual allowed at omega")
    cart_gains: CartGains = Field(default_factory=lambda: [30.0, 8.0])
    distance_m: float = Field(0.5, ge=-0.6, le=0.6)

    @model_validator(mode="after")
    def _shaping(self) -> MoveShaping:
        if (self.omega_rad_s is None) != (self.zeta is None):
            raise ValueError("give both omega_rad_s and zeta (a free swing's), or neither (the model's)")
        check_cart_gains(self.cart_gains)
        if abs(self.distance_m) < 0.01:
            raise ValueError("distance_m: a move of under 1 cm leaves nothing to shape")
        return self


class ShaperIn(MoveShaping):
    kind: Literal["zv", "zvd", "ei"] = Field(description="zero vibration, ZV and derivative, or extra-insensitive")
    distance_m: float = Field(0.5, ge=-0.6, le=0.6, description="the move from the start position, m")
    model: ModelSelector | None = Field(None, description="the rig the shaper is designed for (default: the lab's)")
    actual: ModelSelector | None = Field(None, description="the rig the twin moves (default: the same): e.g. the "
                                         "medium pendulum under a shaper designed for the long one")
    robustness: bool = Field(True, description="also sweep the pendulum's length 30 % either side on the twin for "
                                               "each shaper (28 more moves)")

    @model_validator(mode="after")
    def _rigs(self) -> ShaperIn:
        if self.actual is not None and self.actual.A is not None:
            raise ValueError("actual: the twin needs a rig (pendulum, cart_weight, overrides), not matrices")
        return self


class MoveOut(Strict):
    residual_sway_deg: float = Field(description="peak |alpha| from 2 s after the reference's last step, for 4 s")
    move_time_s: float | None = Field(description="until the cart stays within 5 mm of its target")
    peak_voltage_v: float
    events: list[EventOut]
    reference: list[Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(
        description="[t s, x_ref m] at each step of the reference")
    t_s: list[float]
    x_m: list[float]
    alpha_deg: list[float]
    voltage_v: list[float]


class ShaperOut(Strict):
    kind: str
    designed_from: Literal["model", "given"]
    omega_rad_s: float
    zeta: float
    times_s: list[float]
    amplitudes: list[float]
    duration_s: float = Field(description="how much longer the shaped move's reference takes than a step")
    sensitivity: dict[str, list[float]] = Field(description="residual vibration (eq. 3) over the frequency ratio")
    predicted_residual: float = Field(description="eq. (3) at the twin's own swing: the shaped over the unshaped")
    actual_omega_rad_s: float
    shaped: MoveOut
    unshaped: MoveOut
    residual_ratio: float = Field(description="the twin's shaped residual sway over the unshaped step's")
    robustness: dict[str, list[float | None]] = Field(
        description="(when asked) each shaper (zv, zvd, ei, designed alike) on the twin with the pendulum's length "
                    "off by length_error_pct: its residual sway over a step's on the same pendulum (null: no such "
                    "shaper at this damping)")
