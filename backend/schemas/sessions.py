"""Wire models of live sessions and their commands."""

from __future__ import annotations

import itertools
from typing import Annotated, Literal

from pydantic import Field, model_validator

from ..rig.envelope import MOVE_MAX_S, MOVE_STEPS, PULSE_MAX_S, PULSE_MAX_V
from .common import CartGains, IntegralGains, ModelSelector, Number, RegulatorGains, Strict, check_cart_gains


class SessionIn(Strict):
    backend: Literal["sim", "quanser"] | None = Field(None, description="default: the server's own backend")
    rig: str | None = Field(None, pattern=r"^[A-Za-z0-9_-]{1,40}$",
                            description="a rig on another machine, by its id in GET /api/rigs (a server with --broker)")
    model: ModelSelector | None = None
    imperfect: bool | None = Field(None, description="this server's twin as imperfect as a rig: friction, motor "
                                   "and pendulum drawn within the IP02's tolerances, noisy encoders, seeded (the seed "
                                   "and spread in the session's imperfection); default: on for a student of the class")
    kind: Literal["ip02_spg", "ip02_sip"] | None = Field(
        None, description="the rig's make-up: the gantry's hanging pendulum (SPG), or the single inverted pendulum "
                          "(SIP: the long pendulum up, the cart without its weight, started at mid-track); default: "
                          "the twin's SPG, a board's what is mounted on it (GANTRY_BOARD_KIND)")
    alpha0_deg: float | None = Field(None, ge=-45, le=45, description="kind ip02_sip on the twin: the angle from "
                                     "upright at which the twin's hand holds the pendulum until a balance engages "
                                     "(default 0)")

    @model_validator(mode="after")
    def _sip(self) -> SessionIn:
        if self.alpha0_deg is not None and self.kind != "ip02_sip":
            raise ValueError("alpha0_deg is the inverted pendulum's start angle: give it with kind 'ip02_sip'")
        return self


class FreeSwingCmd(Strict):
    type: Literal["free_swing"]


class ReleaseCmd(Strict):
    type: Literal["release"]
    alpha0_deg: float = Field(ge=-45, le=45)


class SineCmd(Strict):
    type: Literal["sine"]
    amplitude_v: float = Field(ge=0, le=10)
    omega_rad_s: float = Field(gt=0, le=200)


class RegulateCmd(Strict):
    type: Literal["regulate"]
    K: RegulatorGains


class TrackCmd(Strict):
    type: Literal["track"]
    K: IntegralGains
    target_m: float = Field(0.5, ge=-0.6, le=0.6)


class MoveCmd(Strict):
    """The crane's move: the cart loop (no pendulum gains) engaged where the cart is, its reference stepped to
    each offset at its time from the sample the rig engages it (an input shaper's steps, or one)."""

    type: Literal["move"]
    cart_gains: CartGains
    steps: list[Annotated[list[Number], Field(min_length=2, max_length=2)]] = Field(
        min_length=1, max_length=MOVE_STEPS, description="[t s from the start, offset m from where the cart is]; "
                                                         "the first at 0 s, times increasing, within 30 s")

    @model_validator(mode="after")
    def _steps(self) -> MoveCmd:
        check_cart_gains(self.cart_gains)
        times = [t for t, _ in self.steps]
        if times[0] != 0 or any(b <= a for a, b in itertools.pairwise(times)) or times[-1] > MOVE_MAX_S:
            raise ValueError(f"steps: the first at 0 s, times increasing, the last within 30 s; got times {times}")
        if any(not -1.0 <= d <= 1.0 for _, d in self.steps):
            raise ValueError("steps: each offset must be within +/-1 m of where the cart is")
        return self


class BalanceCmd(Strict):
    """The inverted pendulum's balance (kind ip02_sip): v = -K [x_c - x_engaged, alpha_up, xdot_c, alphadot]."""

    type: Literal["balance"]
    K: RegulatorGains


class RaiseCmd(Strict):
    """The twin's hand holds the inverted pendulum still at alpha_deg from upright (kind ip02_sip, motor off)."""

    type: Literal["raise"]
    alpha_deg: float = Field(ge=-45, le=45)
    at_m: float | None = Field(None, ge=-1.0, le=1.0, description="the other hand slides the cart here first, the "
                                                                  "motor off (inside the travel window; default: "
                                                                  "where it is)")


class TapCmd(Strict):
    type: Literal["tap"]
    alpha_dot_rad_s: float = Field(ge=-5, le=5)


class PulseCmd(Strict):
    """An open-loop voltage pulse that the rig ends itself (a board takes these before commissioning)."""

    type: Literal["pulse"]
    voltage_v: float = Field(ge=-PULSE_MAX_V, le=PULSE_MAX_V)
    duration_s: float = Field(gt=0, le=PULSE_MAX_S)


class SimpleCmd(Strict):
    type: Literal["stop", "reset", "record_stop", "heartbeat"]


class CentreCmd(Strict):
    """The cart gently to mid-window, or to ``to_m`` (inside the travel window with 1 cm to spare)."""

    type: Literal["centre"]
    to_m: float | None = Field(None, ge=-1.0, le=1.0)


class RecordCmd(Strict):
    type: Literal["record"]
    label: str = Field("recording", min_length=1, max_length=100)
    duration_s: float | None = Field(None, gt=0, le=600)
    pre_s: float = Field(0.0, ge=0, le=60, description="also keep this much of what came before (the last 60 s are held)")


Command = Annotated[FreeSwingCmd | ReleaseCmd | SineCmd | RegulateCmd | TrackCmd | MoveCmd | TapCmd | PulseCmd
                    | SimpleCmd | CentreCmd | RecordCmd | BalanceCmd | RaiseCmd, Field(discriminator="type")]


class CommandIn(Strict):
    command: Command
