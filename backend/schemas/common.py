"""Shared wire types: the model selector, poles, complex numbers."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictFloat, StrictInt, field_validator, model_validator

from gantry_core import GantryParams, LinearModel

from ..rig.envelope import cart_gains_problem


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @field_validator("*", mode="after")
    @classmethod
    def _no_nul(cls, value: Any) -> Any:
        """No text with a NUL character, in a list or a mapping too: no store keeps one (PostgreSQL refuses it),
        and no name needs one."""
        if _has_nul(value):
            raise ValueError("must not contain a NUL character (\\u0000)")
        return value


def _has_nul(value: Any) -> bool:
    if isinstance(value, str):
        return "\x00" in value
    if isinstance(value, list | tuple | set | frozenset):
        return any(_has_nul(v) for v in value)
    if isinstance(value, dict):
        return any(_has_nul(k) or _has_nul(v) for k, v in value.items())
    return False


Number = StrictFloat | StrictInt
RegulatorGains = Annotated[list[Number], Field(
    min_length=4, max_length=4,
    description="v = -K x: gains on x_c (V/m), alpha (V/rad), xdot_c (V s/m), alphadot (V s/rad)")]
IntegralGains = Annotated[list[Number], Field(
    min_length=5, max_length=5, description="the regulator's four gains, then the gain on x_5 = integral of (u - x_c)")]
CartGains = Annotated[list[Number], Field(
    min_length=2, max_length=2,
    description="the crane's cart loop v = -(kp (x_c - x_ref) + kd xdot_c): kp (V/m, > 0), kd (V s/m, >= 0)")]
# a pole: a number, an [re, im] pair or a string such as "-1.82+1.91j" (parsed by gantry_core)
PoleIn = Number | Annotated[list[Number], Field(min_length=2, max_length=2)] | Annotated[str, Field(max_length=64)]
# a complex number on the wire: [re, im] (an array of two, which every OpenAPI tool reads)
Complex = Annotated[list[float], Field(min_length=2, max_length=2)]


def check_cart_gains(gains: list[float]) -> None:
    """The cart loop's bounds, the rig's own (a ValueError, which pydantic names with the field)."""
    problem = cart_gains_problem(*gains)
    if problem:
        raise ValueError(f"cart_gains: {problem}")


def pair(z: complex) -> Complex:
    return [float(z.real), float(z.imag)]


class ErrorOut(BaseModel):
    """Every refusal: a sentence, or FastAPI's list of {loc, msg, type} for a field."""

    detail: str | list[dict[str, object]]


class ModelSelector(Strict):
    """The rig (pendulum preset, cart weight, overrides) or explicit A and B."""

    pendulum: Literal["long", "medium"] | None = None
    cart_weight: bool | None = None
    overrides: dict[str, Number] | None = None
    A: list[list[Number]] | None = Field(None, max_length=20)
    B: list[list[Number]] | list[Number] | None = Field(None, max_length=20)

    @model_validator(mode="after")
    def _one_kind(self) -> ModelSelector:
        explicit = self.A is not None or self.B is not None
        preset = self.pendulum is not None or self.cart_weight is not None or self.overrides is not None
        if explicit and preset:
            raise ValueError("give either explicit A and B, or pendulum/cart_weight/overrides, not both")
        if explicit and (self.A is None or self.B is None):
            raise ValueError("an explicit model needs both A and B")
        return self

    def params(self) -> GantryParams | None:
        if self.A is not None:
            return None
        return GantryParams.preset(self.pendulum or "long", True if self.cart_weight is None else self.cart_weight,
                                   **(self.overrides or {}))

    def linear(self) -> LinearModel:
        if self.A is not None:
            # LinearModel checks the shapes itself (a ragged or empty A is a DimensionError, i.e. a 422)
            return LinearModel(self.A, self.B)  # type: ignore[arg-type]
        return LinearModel.from_params(self.params())


def resolve(model: ModelSelector | None) -> tuple[LinearModel, GantryParams | None]:
    """The linear model and (unless explicit) the parameters behind it; raises GantryError."""
    sel = model or ModelSelector()
    return sel.linear(), sel.params()
