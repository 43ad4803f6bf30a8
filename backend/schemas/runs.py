"""Wire models of runs (experiments the server carries out on a session) and lab notebooks."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from gantry_core.twin.runs import log_points

from ..rig.envelope import PULSE_MAX_V
from .common import IntegralGains, RegulatorGains, Strict
from .shaping import MoveShaping

NotebookId = Annotated[str | None, Field(None, min_length=1, max_length=40, pattern=r"^[A-Za-z0-9_-]+$",
                                         description="the lab notebook this run belongs to")]
Omega = Annotated[float, Field(ge=0.5, le=50.0, description="rad/s")]


class _Plan(Strict):
    notebook_id: NotebookId = None
    unattended: bool = Field(False, description="twin only: the server keeps the session alive while the run lasts "
                                                "(a script needs no heartbeat); a real rig needs its operator present")


class FreeSwingPlan(_Plan):
    """Part (i): the pendulum swings free with the cart held; on a board, swing it by hand when told."""

    plan: Literal["free_swing"]
    alpha0_deg: float = Field(10.0, ge=-30, le=30, description="release angle on the twin, deg")
    duration_s: float = Field(10.0, ge=3, le=50)

    @model_validator(mode="after")
    def _angle(self) -> FreeSwingPlan:
        if abs(self.alpha0_deg) < 1.0:
            raise ValueError("alpha0_deg: release the pendulum from at least 1 deg, or it has nothing to swing")
        return self


class SineTestPlan(_Plan):
    """Part (ii): re-centre, drive A sin(w t), wait settle_s, measure whole cycles."""

    plan: Literal["sine_test"]
    amplitude_v: float = Field(0.5, gt=0, le=10)
    omega_rad_s: Omega
    settle_s: float | None = Field(None, ge=0, le=60, description="default: 4/(zeta omega_n) of the model, ~24 s")
    cycles: int = Field(5, ge=1, le=50)


class BodeSweepPlan(_Plan):
    """Part (ii) automated: one sine test per frequency, in order (a list, or a range and a count). By default
    (nothing but the plan) 9 points log-spaced from 2 to 10 rad/s with omega_n among them, at the largest
    amplitude the twin predicts keeps the cart inside the travel window at every point."""

    plan: Literal["bode_sweep"]
    amplitude_v: float | None = Field(None, gt=0, le=10, description="default: the largest amplitude (V) that the "
                                      "twin predicts keeps the cart inside the window at every point, from mid-window")
    omegas_rad_s: Annotated[list[Omega], Field(min_length=1, max_length=40)] | None = None
    omega_min_rad_s: Omega | None = None
    omega_max_rad_s: Omega | None = None
    count: int | None = Field(None, ge=2, le=40)
    spacing: Literal["linear", "log"] = Field("log", description="log: log-spaced with omega_n among the points "
                                                                 "(when it lies in the range); linear: equal steps")
    settle_s: float | None = Field(None, ge=0, le=60)
    cycles: int = Field(5, ge=1, le=50)

    @model_validator(mode="after")
    def _frequencies(self) -> BodeSweepPlan:
        ranged = (self.omega_min_rad_s, self.omega_max_rad_s, self.count)
        if self.omegas_rad_s is not None and any(v is not None for v in ranged):
            raise ValueError("give omegas_rad_s, or omega_min_rad_s, omega_max_rad_s and count, not both")
        if self.omegas_rad_s is None:
            lo, hi = self.range()
            if lo >= hi:
                raise ValueError(f"omega_min_rad_s ({lo:g}) must be below omega_max_rad_s ({hi:g})")
        return self

    def range(self) -> tuple[float, float]:
        return (DEFAULT_SWEEP[0] if self.omega_min_rad_s is None else float(self.omega_min_rad_s),
                DEFAULT_SWEEP[1] if self.omega_max_rad_s is None else float(self.omega_max_rad_s))

    def frequencies(self, omega_n_rad_s: float) -> list[float]:
        """The points, rad/s: the list given, or the range's (log-spaced with omega_n among them, or linear)."""
        if self.omegas_rad_s is not None:
            return list(self.omegas_rad_s)
        (lo, hi), n = self.range(), DEFAULT_SWEEP[2] if self.count is None else int(self.count)
        if self.spacing == "log":
            return log_points(lo, hi, n, omega_n_rad_s)
        return [lo + (hi - lo) * i / (n - 1) for i in range(n)]


DEFAULT_SWEEP = (2.0, 10.0, 9)  # rad/s, rad/s, points: the lab's 3 and 7 rad/s inside, and omega_n between


class TapResponsePlan(_Plan):
    """Part (iii): regulate, wait for the pendulum to rest, tap at an exact sample, record."""

    plan: Literal["tap_response"]
    K: RegulatorGains
    alpha_dot_rad_s: float = Field(math.pi / 2, ge=-5, le=5, description="the tap, rad/s (the lab's is pi/2)")
    duration_s: float = Field(8.0, ge=2, le=30)

    @model_validator(mode="after")
    def _tap(self) -> TapResponsePlan:
        if abs(self.alpha_dot_rad_s) < 0.05:
            raise ValueError("alpha_dot_rad_s: a tap of under 0.05 rad/s gives nothing to measure")
        return self


class StepResponsePlan(_Plan):
    """Part (iv): move gently to start_m, then the integral controller's move to target_m."""

    plan: Literal["step_response"]
    K: IntegralGains
    target_m: float = Field(0.5, ge=-0.6, le=0.6)
    start_m: float | None = Field(0.0, ge=-0.6, le=0.6, description="where the move starts (null: where the cart is)")
    duration_s: float = Field(10.0, ge=2, le=30)


class ShapedMovePlan(_Plan, MoveShaping):
    """Crane anti-sway: from start_m, the cart moved distance_m under the cart loop, its reference shaped (ZV,
    ZVD, EI) or a plain step ("none"); the sway left after the move, measured and predicted."""

    plan: Literal["shaped_move"]
    shaper: Literal["zv", "zvd", "ei", "none"] = "zv"
    distance_m: float = Field(0.5, ge=-0.6, le=0.6, description="the move, m, from start_m")
    start_m: float | None = Field(0.0, ge=-0.6, le=0.6, description="where the move starts (null: where the cart is)")


class BalanceTapPlan(_Plan):
    """The inverted pendulum (a session of kind ip02_sip): raise it (the twin's hand), balance it with K, wait for it
    to rest upright, tap it at an exact sample, record; the recovery measured beside the twin's."""

    plan: Literal["balance_tap"]
    K: RegulatorGains = Field(description="the balance's 4 gains on x_c, alpha from upright and their rates "
                                          "(POST /api/gains with controller 'balance')")
    alpha_dot_rad_s: float = Field(math.pi / 2, ge=-3, le=3, description="the tap, rad/s")
    start_deg: float = Field(0.0, ge=-10, le=10, description="the twin's hand raises the pendulum to this angle "
                                                             "from upright, deg (within the balance's window)")
    duration_s: float = Field(6.0, ge=2, le=30)

    @model_validator(mode="after")
    def _tap(self) -> BalanceTapPlan:
        if abs(self.alpha_dot_rad_s) < 0.05:
            raise ValueError("alpha_dot_rad_s: a tap of under 0.05 rad/s gives nothing to measure")
        return self


class CentrePlan(_Plan):
    """Move the cart gently to mid-track, the pendulum at rest."""

    plan: Literal["centre"]


class CommissionPlan(_Plan):
    """Is the rig wired and scaled as the model assumes? The pendulum at rest, a small open-loop pulse out and
    one back, the loop's timing, the board's watchdog; a board takes no law until this passes."""

    plan: Literal["commission"]
    voltage_v: float = Field(1.0, ge=0.3, le=PULSE_MAX_V, description="the pulses' voltage, V (small: open loop)")
    pulse_s: float = Field(0.15, ge=0.05, le=0.3, description="each pulse's length, s")


RunIn = Annotated[FreeSwingPlan | SineTestPlan | BodeSweepPlan | TapResponsePlan | StepResponsePlan | ShapedMovePlan
                  | BalanceTapPlan | CentrePlan | CommissionPlan, Field(discriminator="plan")]
RunState = Literal["queued", "running", "done", "interrupted", "failed"]


class RunCreated(Strict):
    id: str
    state: RunState


class RunOut(Strict):
    id: str
    session_id: str
    notebook_id: str | None
    plan: str
    params: dict[str, Any]
    state: RunState
    progress: float
    t_start_s: float | None
    t_stimulus_s: float | None
    t_end_s: float | None
    prediction: dict[str, Any] | None
    result: dict[str, Any] | None
    recording_id: str | None
    reason: str | None
    created_at: float
    backend: str
    rig_params: dict[str, float] = Field(description="the rig's make-up the prediction was made with")
    step: str | None = Field(None, description="what a running run is doing now (e.g. 're-centring the cart'); "
                                               "null once it has ended")


class NotebookIn(Strict):
    title: str = Field("gantry lab", min_length=1, max_length=200)


Part = Literal["i", "ii", "iii", "iv", "crane", "balance"]


class NotebookPatch(Strict):
    """The notebook's title and its report's details; a field left out is left as it is."""
    title: str | None = Field(None, min_length=1, max_length=200)
    section: str | None = Field(None, max_length=100, description="the lab section, e.g. 'Tuesday 2 pm, bench 3'")
    discussion: dict[Part, Annotated[str, Field(max_length=20000)]] | None = Field(
        None, description="each part's discussion ('i' to 'iv', 'crane' and 'balance'), as the report prints it; a "
                          "part left out is kept")
    failed_runs: Literal["appendix", "drop"] | None = Field(
        None, description="where the report puts failed and interrupted runs: an appendix, or nowhere")
    left_out: list[Annotated[str, Field(min_length=1, max_length=40)]] | None = Field(
        None, max_length=1000, description="the ids of the notebook's runs the report leaves out")


class PartnerIn(Strict):
    name: str = Field(min_length=1, max_length=80, description="a student of the owner's class, by the name they "
                                                               "joined with")
