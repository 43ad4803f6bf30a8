"""The inverted pendulum's run (a session of kind ip02_sip): the balance tapped, its recovery measured beside the
twin's prediction from the state the rig measured at the tap.

On the twin the run raises the pendulum (the twin's hand), engages the courseware's balance, waits for the
pendulum to rest upright and taps it at one sample; on a board the student brings the pendulum up by hand (the
armed balance engages within 10 degrees of upright) and taps it by hand, and the run records that (a tap by hand
has no sample the rig can name, so the board's run says so and ends: record it with 'record' instead).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gantry_core import closed_loop_poles
from gantry_core.explore import window_centre
from gantry_core.twin import runs as measure

from ..schemas.runs import BalanceTapPlan
from .context import RunContext, RunFailedError


def _upright(w: np.ndarray) -> np.ndarray:
    """t, x_c, alpha from upright, V of a window of the rig's rows."""
    return np.column_stack([w[:, 0], w[:, 1], measure.from_upright(w[:, 2]), w[:, 3]])


async def balance_tap(ctx: RunContext, plan: BalanceTapPlan, run: dict[str, Any]) -> None:
    from gantry_core.sip import upright_model

    if ctx.s.describe().get("kind") != "ip02_sip":
        raise RunFailedError("the balance is the inverted pendulum's: open a session of kind 'ip02_sip'")
    if not ctx.twin:
        raise RunFailedError("on the rig the pendulum is brought up and tapped by hand: send 'balance' (it engages "
                             "within 10 deg of upright) and record the tap with 'record'")
    params, rig = ctx.s.params, ctx.s.rig
    await ctx.motor_off()
    # the twin's hands: the pendulum up at start_deg and the cart slid back to mid-track, the motor off (a balance
    # engaged away from it has less room for the tap: from -0.054 m it once had 1 rad/s, not pi/2)
    await ctx.command(type="raise", alpha_deg=plan.start_deg, at_m=window_centre(ctx.s.rig))
    ctx.progress(0.1)
    reply = await ctx.command(type="balance", K=list(plan.K))
    await ctx.until(float(reply["t_applied_s"]) + 1.0)  # the rest is judged on samples after the engagement
    await ctx.at_rest()

    def cart_still() -> bool:  # the pendulum rests first; the cart creeps back to where the balance engaged
        rows = ctx.s.rows_between(ctx.t_s - 1.0, ctx.t_s)
        return rows.shape[0] >= 0.9 * ctx.rate and float(np.ptp(rows[:, 1])) <= 0.001
    await ctx.wait_for(cart_still, 20.0, "the cart coming to rest")
    x_ref = ctx.s.describe().get("balance_x_ref_m")
    ctx.progress(0.25)
    reply = await ctx.command(type="tap", alpha_dot_rad_s=plan.alpha_dot_rad_s)
    _, x0, w = await ctx.response(reply, plan.duration_s, run, 0.25)
    pred = await ctx.compute("predicting the recovery", measure.predict_balance_tap, plan.K, x_ref, x0,
                             plan.duration_s, params, rig)
    wu = _upright(w)
    m, why_m = measure.tap_metrics(wu[:, 0], wu[:, 1], wu[:, 2], wu[:, 3])
    p, why_p = measure.tap_metrics(pred.t_s, pred.x_meas_m, measure.from_upright(pred.alpha_meas_rad),
                                   pred.v_applied_v)
    fell = [e.kind for e in pred.events if e.kind in ("fall", "x_limit", "end_stop")]
    poles = closed_loop_poles(upright_model(params), list(plan.K), "regulator")
    run["prediction"] = {"metrics": p, "series": measure.series(pred), "start_state": x0, "events": fell,
                         "x_ref_m": x_ref}
    run["result"] = {"tap_alpha_dot_rad_s": x0[3], "K": list(plan.K),
                     "poles": [[float(q.real), float(q.imag)] for q in poles],
                     "metrics": measure.paired(m, p, why_m, why_p),
                     "definitions": measure.definitions(m) | {"peak_alpha_deg": "the largest |alpha| from upright"},
                     "series": measure.window_series(w), "alpha_from": "upright"}
