"""Crane anti-sway: an input shaper for the cart's move, checked on the twin against an unshaped step."""

from __future__ import annotations

import math

import numpy as np
from fastapi import APIRouter, Request

from gantry_core import GantryError, GantryParams, LinearModel
from gantry_core.shaping import SHAPER_KINDS, Shaper, design_shaper, residual_vibration, sensitivity
from gantry_core.twin import RigConfig
from gantry_core.twin.moves import OBSERVE_S, SETTLE_S, MoveResult, crane_mode, simulate_move

from ...schemas.design import EventOut
from ...schemas.shaping import MoveOut, ShaperIn, ShaperOut, swing_problem
from ...settings import Settings
from ..convert import refuse_over_budget
from ..deps import SettingsDep
from ..errors import field_errors, unprocessable

router = APIRouter(prefix="/api", tags=["crane"])
RATIOS = np.linspace(0.5, 1.5, 101)  # the robustness curve: the actual swing over the design's
LENGTH_ERRORS = (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3)  # the twin's sweep: the pendulum longer or shorter than designed
EVERY = 20  # the twin's series at 50 Hz: a move's plot, not its samples


@router.post("/shaper")
async def shaper(body: ShaperIn, settings: SettingsDep, request: Request) -> ShaperOut:
    """Singer and Seering's ZV or ZVD, or the EI shaper, for the cart's move; the twin moves with and without it."""
    return await request.app.state.pool.run(compute_shaper, body, settings)


def _move(r: MoveResult) -> MoveOut:
    pick = slice(None, None, EVERY)
    return MoveOut(residual_sway_deg=math.degrees(r.residual_sway_rad),
                   move_time_s=None if math.isnan(r.move_time_s) else r.move_time_s, peak_voltage_v=r.peak_voltage_v,
                   events=[EventOut(kind=e.kind, t_s=e.t_s, detail=e.detail) for e in r.events],
                   reference=[[t, x] for t, x in r.reference], t_s=r.t_s[pick].tolist(), x_m=r.x_m[pick].tolist(),
                   alpha_deg=np.degrees(r.alpha_rad[pick]).tolist(), voltage_v=r.v_applied_v[pick].tolist())


def compute_shaper(body: ShaperIn, settings: Settings | None = None) -> ShaperOut:
    with field_errors("model"):
        model = body.model.linear() if body.model else LinearModel.from_params()
    with field_errors("actual" if body.actual else "model"):
        rig_of = body.actual or body.model
        actual = rig_of.params() if rig_of else GantryParams.preset()
    if model.n_states != 4:
        raise unprocessable("model", f"the crane's swing needs the four-state model (x_c, alpha and their rates), "
                                     f"got {model.n_states} states")
    if actual is None:
        raise unprocessable("actual", "an explicit model (A and B) designs the shaper, but the twin needs a rig: "
                                      "give actual (pendulum, cart_weight, overrides)")
    lo, hi = RigConfig().window_m
    if not lo < body.distance_m < hi:
        raise unprocessable("distance_m", f"the move must end inside the travel window {lo:+.3f} to {hi:+.3f} m "
                                          f"from the start position, got {body.distance_m:g} m")
    with field_errors("cart_gains"):
        if body.omega_rad_s is None:
            omega, zeta = crane_mode(model, body.cart_gains)
        else:
            omega, zeta = float(body.omega_rad_s), float(body.zeta or 0.0)
        actual_omega, actual_zeta = crane_mode(LinearModel.from_params(actual), body.cart_gains)
    for where, w, z in (("model", omega, zeta), ("actual", actual_omega, actual_zeta)):
        problem = swing_problem(w, z)
        if problem:
            raise unprocessable(where, problem)
    with field_errors("kind"):
        s = design_shaper(body.kind, omega, zeta, body.insensitivity)
    if settings is not None:  # the server's one CPU budget: every move simulated, each the reference's length + 6 s
        moves = 2 + (len(LENGTH_ERRORS) * (1 + len(SHAPER_KINDS)) if body.robustness else 0)
        samples = moves * (2 * math.pi / omega + SETTLE_S + OBSERVE_S) * RigConfig().sample_rate_hz
        refuse_over_budget(samples, settings, "robustness" if body.robustness else "omega_rad_s",
                           f"{moves} moves of the twin", "leave out the robustness sweep, or shape a faster swing")
    shaped = simulate_move(body.distance_m, s, body.cart_gains, actual)
    unshaped = simulate_move(body.distance_m, None, body.cart_gains, actual)
    robustness: dict[str, list[float | None]] = {"length_error_pct": [100 * e for e in LENGTH_ERRORS]}
    shapers: dict[str, Shaper | None] = {}
    for k in SHAPER_KINDS if body.robustness else ():
        try:
            shapers[k] = s if k == s.kind else design_shaper(k, omega, zeta, body.insensitivity)
        except GantryError:  # an EI with no solution at this damping: no curve, not a refusal of the answer
            shapers[k] = None
    # each shaper on the twin with the pendulum's length off by e, over a step's sway on that pendulum
    for e in LENGTH_ERRORS if body.robustness else ():
        wrong = actual.with_overrides(l_p=actual.l_p * (1 + e), L_p=actual.L_p * (1 + e))
        step = max(simulate_move(body.distance_m, None, body.cart_gains, wrong).residual_sway_rad, 1e-12)
        for name, sk in shapers.items():
            sway = None if sk is None else simulate_move(body.distance_m, sk, body.cart_gains, wrong).residual_sway_rad
            robustness.setdefault(name, []).append(None if sway is None else sway / step)
    return ShaperOut(kind=s.kind, designed_from="model" if body.omega_rad_s is None else "given", omega_rad_s=omega,
                     zeta=zeta, times_s=list(s.times_s), amplitudes=list(s.amplitudes), duration_s=s.duration_s,
                     robustness=robustness,
                     sensitivity={"ratio": RATIOS.tolist(), "residual": sensitivity(s, list(RATIOS))},
                     predicted_residual=residual_vibration(s, actual_omega, actual_zeta),
                     actual_omega_rad_s=actual_omega, shaped=_move(shaped), unshaped=_move(unshaped),
                     residual_ratio=shaped.residual_sway_rad / max(unshaped.residual_sway_rad, 1e-12))
