"""Predictions of the digital twin: one run, or a batch of designs."""

from __future__ import annotations

import base64
import json

import numpy as np
from fastapi import APIRouter, Request, Response

from gantry_core import GantryParams
from gantry_core.twin import Event, simulate, simulate_batch
from gantry_core.twin.runs import definitions

from ...errors import finite
from ...schemas.common import resolve
from ...schemas.design import BatchIn, BatchOut, DesignOut, EventOut, SimulateIn, SimulateOut
from ...settings import Settings
from ..convert import check_budget, controller_spec, rig_config, scenario, start_x_m
from ..deps import SettingsDep
from ..errors import field_errors, unprocessable

router = APIRouter(prefix="/api/simulate", tags=["simulate"])


def events_out(events: list[Event]) -> list[EventOut]:
    return [EventOut(kind=e.kind, t_s=e.t_s, detail=e.detail) for e in events]


@router.post("", response_model=SimulateOut)
async def simulate_one(body: SimulateIn, settings: SettingsDep, request: Request) -> Response:
    """One sampled-data run of the twin (quantised, filtered, saturated, limited); 503 when the workers are busy."""
    check_budget(body, 1, settings)
    return Response(await request.app.state.pool.run(run_one, body, settings), media_type="application/json")


def run_one(body: SimulateIn, settings: Settings) -> bytes:
    """In a design worker: the answer's JSON itself. Built here, not as a SimulateOut that the server would
    validate and encode again: for a 30 s run at 200 Hz that was most of the request's time."""
    params = _model_params(body)
    spec, alpha0, hold = controller_spec(body.controller, x_start_m=start_x_m(body))
    rig = rig_config(body, settings)
    r = simulate(spec, scenario(body, alpha0, hold, rig), params, rig, body.output_rate_hz, body.settling_band)

    def series(a: np.ndarray) -> list[float] | str:
        if body.encoding == "f32":
            return base64.b64encode(a.astype("<f4").tobytes()).decode("ascii")
        return a.tolist()

    out = {"t_s": series(r.t_s), "x_m": series(r.x_m), "alpha_rad": series(r.alpha_rad),
           "voltage_v": series(r.v_applied_v), "events": [e.model_dump() for e in events_out(r.events)],
           "metrics": finite(r.metrics), "metric_notes": r.reasons, "metric_definitions": definitions(r.metrics)}
    return json.dumps(out, allow_nan=False).encode()


@router.post("/batch")
async def simulate_many(body: BatchIn, settings: SettingsDep, request: Request) -> BatchOut:
    """Many designs on one scenario; feasible means no saturation, no window trip, no end stop."""
    check_budget(body, len(body.designs), settings)
    return await request.app.state.pool.run(run_batch, body, settings)


def run_batch(body: BatchIn, settings: Settings) -> BatchOut:
    params = _model_params(body)
    specs = [controller_spec(d, f"designs.{i}", start_x_m(body)) for i, d in enumerate(body.designs)]
    if len({(a, h) for _, a, h in specs}) > 1:
        raise unprocessable("designs", "a batch shares one scenario: free-swing designs cannot be mixed with others")
    _, alpha0, hold = specs[0]
    rig = rig_config(body, settings)
    res = simulate_batch([s for s, _, _ in specs], scenario(body, alpha0, hold, rig), params, rig,
                         min(body.output_rate_hz, 200.0), body.settling_band)
    return BatchOut(results=[DesignOut(metrics=finite(r.metrics), events=events_out(r.events), feasible=r.feasible)
                             for r in res])


def _model_params(body: SimulateIn | BatchIn) -> GantryParams:
    """The twin needs physical parameters: an explicit A, B cannot drive the nonlinear plant."""
    if body.model is not None and body.model.A is not None:
        raise unprocessable("model", "the twin simulates the physical rig: give pendulum/cart_weight/overrides, not A and B")
    with field_errors("model.overrides"):
        _, params = resolve(body.model)
    return params or GantryParams()
