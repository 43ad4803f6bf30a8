"""Calibration: fit the model's uncertain parameters to a rig's recorded runs; accept them as the board's model.

The fit (gantry_core.calibrate: least squares on the nonlinear twin, driven by the very volts each run
applied) runs in the design worker pool. An accepted calibration is the board's model for every later session
on it: its predictions and the rig's own pre-checks (the tap room, the sine's travel) use it.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Header, Request
from pydantic import Field

from gantry_core.calibrate import Calibration, Record, fit, predict
from gantry_core.params import GantryParams
from gantry_core.twin import RigConfig
from gantry_core.twin.runs import cut_window

from ...errors import SessionStateError, finite
from ...runs.report import recording_data, window_of
from ...schemas.common import ErrorOut, Strict
from ..auth import operator
from ..errors import unprocessable

router = APIRouter(tags=["calibration"], responses={422: {"model": ErrorOut, "description": "bad runs or names"}})
FITTABLE = Literal["B_eq", "B_p", "gain", "M_p", "l_p", "J_m", "K_g", "eta_g", "eta_m", "M_w"]
PLANS = ("free_swing", "sine_test", "tap_response", "step_response")
MAX_SAMPLES = 300_000  # a request's records, at most 5 min at 1 kHz: ~60 twin runs of them take ~10 s of a worker
ACCEPT_RANGE = (0.2, 5.0)  # an accepted value within this factor of the model's (the rig's pre-checks use it)


class CalibrateIn(Strict):
    run_ids: list[Annotated[str, Field(min_length=1, max_length=40)]] = Field(
        min_length=1, max_length=20, description="done runs of free_swing, sine_test, tap_response or step_response")
    names: list[FITTABLE] = Field(["B_eq", "B_p", "gain"], min_length=1, max_length=6)


class AcceptIn(Strict):
    fitted: dict[FITTABLE, Annotated[float, Field(gt=0)]] = Field(min_length=1)


def records(storage: Any, runs: list[dict[str, Any]]) -> tuple[list[Record], GantryParams, float]:
    """Each run's measured window as a Record (the applied volts, x_c, alpha, the measured start state)."""
    out, params, rate = [], None, 1000.0
    for run in runs:
        win = window_of(run)
        got = recording_data(storage, run) if win else None
        x0 = (run.get("prediction") or {}).get("start_state")
        if run["plan"] not in PLANS or win is None or got is None or not x0 or len(x0) < 4:
            raise unprocessable("run_ids", f"run {run['id']} ({run['plan']}, {run['state']}) has no measured window "
                                           f"to fit: use done runs of {', '.join(PLANS)}")
        rec, data = got
        rate = float(rec["sample_rate_hz"])
        w = cut_window(data, win[0], win[1], rate)
        # the stimulus' own row was read before the command took effect (a release moves alpha at once): the
        # record starts from the state the rig applied it to, as the replay does
        w[0, 1], w[0, 2] = x0[0], x0[1]
        out.append(Record.of(w[:, 3], w[:, 1], w[:, 2], x0[:4],
                             hold_cart=run["plan"] == "free_swing" and run.get("backend") == "sim"))
        params = params or GantryParams(**(run.get("rig_params") or {}))
    return out, params or GantryParams(), rate


def _fit(recs: list[Record], params: GantryParams, rate: float, names: list[str]) -> dict[str, Any]:
    rig = RigConfig(sample_rate_hz=rate)
    t0 = time.perf_counter()
    cal: Calibration = fit(recs, params, rig, names)
    per_run = []
    for r in recs:
        before = predict(r, params, rig)[:, 1] - r.alpha_rad
        after = predict(r, cal.params, rig, cal.gain)[:, 1] - r.alpha_rad
        per_run.append({"rms_alpha_deg_before": math.degrees(float((before**2).mean() ** 0.5)),
                        "rms_alpha_deg_after": math.degrees(float((after**2).mean() ** 0.5))})
    return {"names": list(cal.names), "model": cal.model, "fitted": cal.fitted, "std": cal.std,
            "rms_before": cal.rms_before, "rms_after": cal.rms_after, "per_run": per_run,
            "evaluations": cal.evaluations, "elapsed_s": time.perf_counter() - t0}


@router.post("/api/calibrate")
async def calibrate(request: Request, body: Annotated[CalibrateIn, Body()]) -> dict[str, Any]:
    """Fit ``names`` (default B_eq, B_p and an actuator gain) to the runs' recordings; the fitted values with
    their standard errors, and each run's RMS alpha prediction error before and after, side by side."""
    lab = request.app.state.lab
    runs = []
    for rid in body.run_ids:
        run = await asyncio.to_thread(lab.runs.store.run, rid)
        if run is None:
            raise unprocessable("run_ids", f"no run {rid!r}")
        runs.append(run)
    recs, params, rate = await asyncio.to_thread(records, lab.storage, runs)
    n = sum(r.volts.size for r in recs)
    if n > MAX_SAMPLES:
        raise unprocessable("run_ids", f"these runs hold {n} samples, over the limit of {MAX_SAMPLES} per request: "
                                       "fit fewer or shorter runs")
    out = await request.app.state.pool.run(_fit, recs, params, rate, list(body.names))
    for r, run in zip(out["per_run"], runs, strict=True):
        r |= {"id": run["id"], "plan": run["plan"]}
    return finite(out)


@router.get("/api/rig/calibration")
async def accepted(request: Request) -> dict[str, Any]:
    """The board's accepted calibration (its model for every new session on it), or null values."""
    lab = request.app.state.lab
    got = await asyncio.to_thread(lab.runs.store.calibration, lab.board)
    return {"board": lab.board, "fitted": got["fitted"] if got else None, "at": got["at"] if got else None}


@router.post("/api/rig/calibration", responses={
    401: {"model": ErrorOut, "description": "not the operator of the board's session"},
    409: {"model": ErrorOut, "description": "no session on a board (the twin is its own model)"}})
async def accept(request: Request, body: Annotated[AcceptIn, Body()],
                 authorization: Annotated[str | None, Header()] = None) -> dict[str, Any]:
    """Accept a calibration as the board's model, by the operator of its session (until the lab's roles give
    this to the instructor). New sessions on the board use it for predictions and the rig's pre-checks."""
    lab = request.app.state.lab
    board = next((s for s in lab.live() if s.on_board), None)
    if board is None:
        raise SessionStateError("accept a calibration from the board's session (open one on the board first); "
                                "the twin is its own model")
    await operator(board, authorization, lab)
    fitted = {k: float(v) for k, v in body.fitted.items() if k != "gain"}
    model = GantryParams()
    for k, v in body.fitted.items():
        ref = 1.0 if k == "gain" else float(getattr(model, k))
        if not ACCEPT_RANGE[0] * ref <= v <= ACCEPT_RANGE[1] * ref:
            raise unprocessable("fitted", f"{k} = {v:g} is more than {ACCEPT_RANGE[1]:g} times from the model's "
                                          f"{ref:g}: that is not a calibration of this rig; fit again")
    try:
        dataclasses.replace(model, **fitted)
    except (TypeError, ValueError) as exc:
        raise unprocessable("fitted", str(exc)) from None
    await asyncio.to_thread(lab.runs.store.save_calibration, lab.board, dict(body.fitted))
    return {"board": lab.board, "fitted": dict(body.fitted), "applies_to": "new sessions on the board"}
