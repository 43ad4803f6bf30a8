"""The plans: what each run does on its session, and what it measures, beside the twin's prediction.

Each plan takes the session to a known start (re-centred, the pendulum at
rest), applies its stimulus at one sample that the rig names, waits in the
session's clock, cuts the exact window and measures it with gantry_core. The
prediction starts from the state the rig measured at the stimulus.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gantry_core import (
    GantryError,
    LinearModel,
    closed_loop_poles,
    coupled_mode,
    free_swing,
    frequency_response,
    pendulum_frequency,
)
from gantry_core.explore import window_centre
from gantry_core.twin import runs as measure

from ..schemas.runs import (
    BalanceTapPlan,
    BodeSweepPlan,
    CentrePlan,
    CommissionPlan,
    FreeSwingPlan,
    ShapedMovePlan,
    SineTestPlan,
    StepResponsePlan,
    TapResponsePlan,
)
from .balance import balance_tap
from .commission import COMMISSION_LENGTH_S, commission
from .context import RunContext, RunFailedError
from .crane import move_length_s, shaped_move

MOVE_ALLOWANCE_S = 25.0  # how long a re-centring may take, for the recording's length


def _poles(K: list[float], model: LinearModel, integral: bool) -> list[list[float]]:
    return [[float(p.real), float(p.imag)]
            for p in closed_loop_poles(model, K, "integral" if integral else "regulator")]


def expected_length_s(plan: Any, model: LinearModel) -> float:
    """The run's length in the session's clock, for its recording (with room for re-centring)."""
    if isinstance(plan, FreeSwingPlan):
        return plan.duration_s + 1.0
    if isinstance(plan, SineTestPlan | BodeSweepPlan):
        settle = plan.settle_s if plan.settle_s is not None else measure.auto_settle_s(model)
        omegas = [plan.omega_rad_s] if isinstance(plan, SineTestPlan) else plan.frequencies(coupled_mode(model)[0])
        return sum(measure.sine_length_s(w, settle, plan.cycles) + MOVE_ALLOWANCE_S for w in omegas)
    if isinstance(plan, TapResponsePlan | StepResponsePlan | BalanceTapPlan):
        return plan.duration_s + 2 * MOVE_ALLOWANCE_S
    if isinstance(plan, CommissionPlan):
        return COMMISSION_LENGTH_S
    if isinstance(plan, ShapedMovePlan):
        return move_length_s(plan, model) + 2 * MOVE_ALLOWANCE_S
    return MOVE_ALLOWANCE_S


async def run_plan(ctx: RunContext, plan: Any, run: dict[str, Any]) -> None:
    """Carry out the plan; fills run's t_stimulus_s, prediction and result."""
    if isinstance(plan, FreeSwingPlan):
        await _free_swing(ctx, plan, run)
    elif isinstance(plan, SineTestPlan):
        run["result"], run["prediction"] = await sine_point(ctx, plan.amplitude_v, plan.omega_rad_s, plan.settle_s,
                                                            plan.cycles, run, 0.0, 1.0)
    elif isinstance(plan, BodeSweepPlan):
        await _sweep(ctx, plan, run)
    elif isinstance(plan, TapResponsePlan):
        await _tap(ctx, plan, run)
    elif isinstance(plan, StepResponsePlan):
        await _step(ctx, plan, run)
    elif isinstance(plan, ShapedMovePlan):
        await shaped_move(ctx, plan, run)
    elif isinstance(plan, BalanceTapPlan):
        await balance_tap(ctx, plan, run)
    elif isinstance(plan, CommissionPlan):
        await commission(ctx, plan, run)
    elif isinstance(plan, CentrePlan):
        reply = await ctx.move()
        run["t_stimulus_s"] = reply.get("t_applied_s")
        run["result"] = {"x_final_m": float(ctx.s.rows_between(ctx.t_s - 0.01, ctx.t_s)[-1, 1])}


# ---- part (i) ----------------------------------------------------------------------------------

async def _free_swing(ctx: RunContext, plan: FreeSwingPlan, run: dict[str, Any]) -> None:
    if ctx.twin:
        reply = await ctx.command(type="release", alpha0_deg=plan.alpha0_deg)
    else:  # a real pendulum is swung by hand: the window starts when the student is told to let go
        reply = await ctx.command(type="free_swing")
        ctx.notes.append("on the rig the pendulum is swung by hand: the window starts when the run said 'let go now'")
    _, x0, w = await ctx.response(reply, plan.duration_s, run)
    p = ctx.s.params
    pred = await ctx.compute("predicting the swing", measure.predict_free_swing, x0, plan.duration_s, p, ctx.s.rig)
    try:
        meas = free_swing(w[:, 0], w[:, 2])
    except GantryError as exc:
        raise RunFailedError(f"no swing to measure: {exc}") from None
    twin = free_swing(pred.t_s, pred.alpha_meas_rad)
    run["prediction"] = {"omega_p_rad_s": twin.omega_p_rad_s, "zeta": twin.damping_ratio, "series": measure.series(pred),
                         "start_state": x0}
    run["result"] = {"omega_p_rad_s": meas.omega_p_rad_s, "period_s": meas.period_s, "zeta": meas.damping_ratio,
                     "omega_p_eq11_rad_s": pendulum_frequency(p),
                     "error_vs_eq11_pct": 100 * (meas.omega_p_rad_s / pendulum_frequency(p) - 1),
                     "peaks": len(meas.peak_times_s), "series": measure.window_series(w)}


# ---- part (ii) ---------------------------------------------------------------------------------

async def sine_point(ctx: RunContext, amplitude_v: float, omega: float, settle_s: float | None, cycles: int,
                     run: dict[str, Any], p0: float, p1: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """One sine test: re-centre, drive, wait settle_s + cycles, measure; (result, prediction). The steps it
    tells are prefixed with ctx.stage (a sweep's 'point 3 of 9, 3.1 rad/s')."""
    params, rig = ctx.s.params, ctx.s.rig
    model = LinearModel.from_params(params)
    settle = settle_s if settle_s is not None else measure.auto_settle_s(model)
    length = measure.sine_length_s(omega, settle, cycles)
    await ctx.move()
    ctx.progress(p0 + 0.1 * (p1 - p0))
    reply = await ctx.command(type="sine", amplitude_v=amplitude_v, omega_rad_s=omega, horizon_s=length + 1.0)
    # one sample past the measured cycles: sine_response's window ends on the last whole period
    t0, x0, w = await ctx.response(reply, length + 1.0 / ctx.rate, run, p0 + 0.1 * (p1 - p0), p1)
    try:
        meas = measure.sine_measure(w[:, 0], w[:, 2], omega, amplitude_v, settle)
    except GantryError as exc:
        raise RunFailedError(f"the sine test at {omega:g} rad/s gives no fit: {exc}") from None
    g_lin, ph_lin = measure.model_point(model, omega)
    twin = await ctx.compute(f"predicting the sine at {omega:g} rad/s", measure.twin_gain, amplitude_v,
                             omega, settle, cycles, x0, params, rig)
    meas["phase_deg"] = measure.phase_like(meas["phase_deg"], ph_lin)
    twin["phase_deg"] = measure.phase_like(twin["phase_deg"], ph_lin)
    result: dict[str, Any] = {
        "omega_rad_s": omega, "amplitude_v": amplitude_v, "settle_s": settle, "cycles": cycles, "t_stimulus_s": t0,
        "length_s": length, **meas,
        "model_gain_rad_per_v": g_lin, "model_gain_db": 20 * math.log10(g_lin), "model_phase_deg": ph_lin,
        "error_vs_model_pct": 100 * (meas["gain_rad_per_v"] / g_lin - 1),
        "twin_gain_rad_per_v": twin["gain_rad_per_v"], "twin_phase_deg": twin["phase_deg"], "note": None,
    }
    if abs(twin["gain_rad_per_v"] - g_lin) > measure.LINEAR_TOLERANCE * g_lin:
        v_lin, a_lin = await ctx.compute(f"finding the linear range at {omega:g} rad/s", measure.linear_range,
                                         omega, settle, cycles, params, rig, amplitude_v)
        result |= {"linear_limit_v": v_lin, "linear_limit_alpha_deg": a_lin}
        result["note"] = (
            f"beyond the linear range: the pendulum swings +/-{meas['alpha_amplitude_deg']:.1f} deg, where sin(alpha) "
            f"is no longer alpha (the swing's own frequency falls with its amplitude), so the linear model's "
            f"{g_lin:.3f} rad/V does not hold; the twin, nonlinear as the rig is, predicts "
            f"{twin['gain_rad_per_v']:.3f} rad/V at this amplitude. At {omega:g} rad/s the linear "
            f"model holds (within {100 * measure.LINEAR_TOLERANCE:g} %) up to about {v_lin:.2g} V, a swing of "
            f"+/-{a_lin:.1f} deg.")
    return result, {"gain_rad_per_v": twin["gain_rad_per_v"], "phase_deg": twin["phase_deg"],
                    "alpha_amplitude_deg": twin["alpha_amplitude_deg"], "start_state": x0}


async def _sweep(ctx: RunContext, plan: BodeSweepPlan, run: dict[str, Any]) -> None:
    model = LinearModel.from_params(ctx.s.params)
    omegas = plan.frequencies(coupled_mode(model)[0])
    amplitude, chosen = plan.amplitude_v, None
    if amplitude is None:  # the largest that the twin predicts keeps the cart in the window at every point
        settle = plan.settle_s if plan.settle_s is not None else measure.auto_settle_s(model)
        centre = (window_centre(ctx.s.rig), 0.0, 0.0, 0.0)  # each point starts re-centred
        amplitude, limiting = await ctx.compute("choosing the amplitude: the largest the twin keeps in the window",
                                                measure.largest_sine_amplitude, omegas, settle, plan.cycles, centre,
                                                ctx.s.params, ctx.s.rig)
        if amplitude <= 0.0:
            raise RunFailedError(f"no amplitude keeps the cart inside the travel window at {limiting:g} rad/s: "
                                 "give omega_min_rad_s higher")
        chosen = {"amplitude_v": amplitude, "limited_by_omega_rad_s": limiting,
                  "rule": "the largest amplitude (to 0.05 V, 90 %) at which the twin keeps the cart inside the travel "
                          "window at every point, from mid-window"}
        ctx.notes.append(f"amplitude {amplitude:g} V chosen: the largest that stays in the window at every point "
                         f"(limited at {limiting:.3g} rad/s)")
    points: list[dict[str, Any]] = []
    run["result"] = {"points": points, "omegas_rad_s": omegas, "amplitude_v": amplitude, "amplitude_chosen": chosen}
    try:
        for i, w in enumerate(omegas):
            ctx.stage = f"point {i + 1} of {len(omegas)}, {w:.3g} rad/s"
            point, _ = await sine_point(ctx, amplitude, w, plan.settle_s, plan.cycles, run,
                                        i / len(omegas), (i + 1) / len(omegas))
            points.append(point)
            ctx.save()
    finally:
        ctx.stage = ""
    grid = np.geomspace(min(omegas) / 2, max(omegas) * 2, 200)
    curve = frequency_response(model, grid)
    # the curve's phase on the same branch as the points' (unwrapped from 0.01 rad/s up)
    shift = 360.0 * round((measure.model_point(model, float(grid[0]))[1] - float(curve.phase_deg[0])) / 360.0)
    wn, zeta = coupled_mode(model)
    run["prediction"] = {"omega_rad_s": grid.tolist(), "gain_rad_per_v": curve.magnitude.tolist(),
                         "gain_db": curve.magnitude_db.tolist(), "phase_deg": (curve.phase_deg + shift).tolist(),
                         "omega_n_rad_s": wn, "zeta": zeta}
    worst = max(points, key=lambda q: abs(q["error_vs_model_pct"]))
    run["result"] = {"points": points, "max_error_vs_model_pct": worst["error_vs_model_pct"],
                     "peak_omega_rad_s": max(points, key=lambda q: q["gain_rad_per_v"])["omega_rad_s"],
                     "omegas_rad_s": omegas, "amplitude_v": amplitude, "amplitude_chosen": chosen}


# ---- parts (iii) and (iv) ----------------------------------------------------------------------

async def _tap(ctx: RunContext, plan: TapResponsePlan, run: dict[str, Any]) -> None:
    params, rig = ctx.s.params, ctx.s.rig
    await ctx.move()
    ctx.progress(0.15)
    reply = await ctx.command(type="regulate", K=list(plan.K))
    x_ref = float(reply["session"]["controller"]["x_ref_m"])
    await ctx.at_rest()
    ctx.progress(0.25)
    if not ctx.twin:
        raise RunFailedError("on the rig the pendulum is tapped by hand: record the tap with 'record' and analyse it")
    reply = await ctx.command(type="tap", alpha_dot_rad_s=plan.alpha_dot_rad_s)
    _, x0, w = await ctx.response(reply, plan.duration_s, run, 0.25)
    pred = await ctx.compute("predicting the tap", measure.predict_tap, plan.K, x_ref, x0, plan.duration_s, params, rig)
    m, why_m = measure.tap_metrics(w[:, 0], w[:, 1], w[:, 2], w[:, 3])
    p, why_p = measure.tap_metrics(pred.t_s, pred.x_meas_m, pred.alpha_meas_rad, pred.v_applied_v)
    model = LinearModel.from_params(params)
    run["prediction"] = {"metrics": p, "series": measure.series(pred), "start_state": x0, "x_ref_m": x_ref}
    run["result"] = {"tap_alpha_dot_rad_s": x0[3], "K": list(plan.K), "poles": _poles(list(plan.K), model, False),
                     "metrics": measure.paired(m, p, why_m, why_p), "definitions": measure.definitions(m),
                     "series": measure.window_series(w)}


async def _step(ctx: RunContext, plan: StepResponsePlan, run: dict[str, Any]) -> None:
    params, rig = ctx.s.params, ctx.s.rig
    lo, hi = rig.window_m
    if not lo < plan.target_m < hi:
        raise RunFailedError(f"target_m {plan.target_m:g} m is outside the travel window {lo:+.3f} to {hi:+.3f} m")
    if plan.start_m is not None:
        await ctx.move(plan.start_m)
    ctx.progress(0.2)
    reply = await ctx.command(type="track", K=list(plan.K), target_m=plan.target_m)
    _, x0, w = await ctx.response(reply, plan.duration_s, run, 0.2)
    pred = await ctx.compute("predicting the move", measure.predict_step, plan.K, plan.target_m, x0, plan.duration_s, params, rig)
    m, why_m = measure.step_metrics(w[:, 0], w[:, 1], w[:, 2], w[:, 3], plan.target_m)
    p, why_p = measure.step_metrics(pred.t_s, pred.x_meas_m, pred.alpha_meas_rad, pred.v_applied_v, plan.target_m)
    model = LinearModel.from_params(params)
    run["prediction"] = {"metrics": p, "series": measure.series(pred), "start_state": x0}
    run["result"] = {"target_m": plan.target_m, "K": list(plan.K), "poles": _poles(list(plan.K), model, True),
                     "metrics": measure.paired(m, p, why_m, why_p), "definitions": measure.definitions(m),
                     "series": measure.window_series(w)}
