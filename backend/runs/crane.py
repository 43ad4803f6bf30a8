"""Crane anti-sway (the gantry as an overhead crane): a move of the cart under its position loop, the reference
shaped or a plain step, and the sway it leaves, measured beside the twin's prediction from the same start."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gantry_core import GantryError, LinearModel
from gantry_core.shaping import design_shaper
from gantry_core.twin.moves import OBSERVE_S, SETTLE_S, MoveResult, crane_mode, move_metrics, move_steps, simulate_steps

from ..schemas.runs import ShapedMovePlan
from ..schemas.shaping import swing_problem
from .context import RunContext, RunFailedError


def move_length_s(plan: ShapedMovePlan, model: LinearModel) -> float:
    """The move's window: the shaper's length (at most a period of the swing, two half damped periods for ZVD
    and EI: the undamped period is within 0.1 % of it here), then the sway read."""
    omega = plan.omega_rad_s or crane_mode(model, plan.cart_gains)[0]
    return (0.0 if plan.shaper == "none" else 2 * math.pi / omega) + SETTLE_S + OBSERVE_S


def _metrics(residual_rad: float, move_time_s: float, peak_v: float) -> dict[str, float | None]:
    """The move's numbers; a cart that never stayed near its target has no move time (null)."""
    return {"residual_sway_deg": math.degrees(residual_rad),
            "move_time_s": None if math.isnan(move_time_s) else move_time_s, "peak_voltage_v": peak_v}


async def shaped_move(ctx: RunContext, plan: ShapedMovePlan, run: dict[str, Any]) -> None:
    params, rig = ctx.s.params, ctx.s.rig
    model = LinearModel.from_params(params)
    try:
        omega, zeta = ((plan.omega_rad_s, plan.zeta or 0.0) if plan.omega_rad_s is not None
                       else crane_mode(model, plan.cart_gains))
        shaper = None if plan.shaper == "none" else design_shaper(plan.shaper, omega, zeta, plan.insensitivity)
        steps = move_steps(plan.distance_m, shaper)
    except GantryError as exc:
        raise RunFailedError(f"no shaper for this move: {exc}") from None
    problem = swing_problem(omega, zeta)
    if problem:
        raise RunFailedError(problem)
    if plan.start_m is not None:
        await ctx.move(plan.start_m)
    await ctx.at_rest(within_s=30.0, still_rad=math.radians(0.5))  # a swing left from the centring is no residual
    ctx.progress(0.2)
    ctx.step = f"moving the cart {plan.distance_m:+g} m ({'unshaped' if shaper is None else shaper.kind.upper()})"
    reply = await ctx.command(type="move", cart_gains=list(plan.cart_gains), steps=[[t, d] for t, d in steps])
    length = steps[-1][0] + SETTLE_S + OBSERVE_S
    _, x0, w = await ctx.response(reply, length, run, 0.2)
    pred: MoveResult = await ctx.compute("predicting the move", simulate_steps, steps, plan.cart_gains, params, rig, x0)
    reference = [(t, x0[0] + d) for t, d in steps]
    residual, move_time = move_metrics(w[:, 0], w[:, 1], w[:, 2], reference)
    measured = _metrics(residual, move_time, float(np.max(np.abs(w[:, 3]))))
    # predicted as measured: from the twin's encoder readings, not its true state (a count is 0.088 deg)
    p_sway, p_time = move_metrics(pred.t_s, pred.x_meas_m, pred.alpha_meas_rad, reference)
    predicted = _metrics(p_sway, p_time, pred.peak_voltage_v)
    every = 10
    run["prediction"] = {"metrics": predicted, "start_state": x0,
                         "series": {"t_s": pred.t_s[::every].tolist(), "x_m": pred.x_meas_m[::every].tolist(),
                                    "alpha_rad": pred.alpha_meas_rad[::every].tolist(),
                                    "voltage_v": pred.v_applied_v[::every].tolist()}}
    run["result"] = {
        "shaper": None if shaper is None else {"kind": shaper.kind, "times_s": list(shaper.times_s),
                                               "amplitudes": list(shaper.amplitudes), "omega_rad_s": omega,
                                               "zeta": zeta, "designed_from": "model" if plan.omega_rad_s is None
                                               else "given"},
        "distance_m": plan.distance_m, "cart_gains": list(plan.cart_gains), "length_s": length,
        "reference": [list(p) for p in reference], "steps": [list(p) for p in steps],
        "metrics": {k: {"measured": v, "predicted": predicted[k]} for k, v in measured.items()},
        "definitions": {"residual_sway_deg": f"peak |alpha| from {SETTLE_S:g} s after the reference's last step, "
                                             f"for {OBSERVE_S:g} s",
                        "move_time_s": "until the cart stays within 5 mm of its target"},
        "series": {"t_s": w[::every, 0].tolist(), "x_m": w[::every, 1].tolist(), "alpha_rad": w[::every, 2].tolist(),
                   "voltage_v": w[::every, 3].tolist()}}
