"""The design explorer: a map of designs streamed as its cells are computed, and auto-tune.

Both run in the design worker pool (never in the event loop, never beside a rig's loop), under the pool's
rules: a full pool is a 503 at once. The map streams newline-delimited JSON: a header, then one line per
chunk of cells (so a page draws as they arrive and shows progress), then a last line with the totals.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import AsyncIterator
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import StreamingResponse

from gantry_core import ParameterError
from gantry_core.design import validate_poles
from gantry_core.explore import (
    DURATION_S,
    REPORT_DESIGNS,
    Constraints,
    Design,
    Evaluated,
    GridAxis,
    autotune,
    autotune_runs,
    design_of,
    evaluate,
    grid_designs,
    locate,
)
from gantry_core.twin import RigConfig

from ...errors import finite
from ...schemas.common import pair
from ...schemas.explore import BaseDesignIn, ConstraintsIn, EvaluatedOut, ExploreIn, TuneIn, TuneOut
from ..convert import refuse_over_budget
from ..errors import field_errors

router = APIRouter(prefix="/api", tags=["design"])
DEFAULT_BASE = {"regulator": "table 5", "integral": "table 8"}
CHUNKS = 10  # progress in tenths


def base_design(controller: str, body: BaseDesignIn) -> Design:
    """The request's base design, its gaps filled from the report's (Table 5 or Table 8)."""
    ref = design_of(REPORT_DESIGNS[DEFAULT_BASE[controller]][1])
    n = 2 if controller == "regulator" else 3
    with field_errors("base.extra_poles"):
        extra = ref.extra_poles
        if body.extra_poles is not None:
            if len(body.extra_poles) != n:
                raise ParameterError(f"the {controller} takes {n} extra poles (with the dominant pair, {n + 2}), "
                                     f"got {len(body.extra_poles)}")
            extra = tuple(complex(p) for p in validate_poles(body.extra_poles, n))  # left half-plane, in pairs
    with field_errors("base"):
        return Design(body.zeta or ref.zeta, body.omega_n_rad_s or ref.omega_n_rad_s, extra, body.extra_scale)


def constraints(body: ConstraintsIn) -> Constraints:
    return Constraints(body.v_margin, body.chatter_v, body.overshoot_pct)


def out(e: Evaluated) -> dict[str, Any]:
    d = e.design
    return {"zeta": d.zeta, "omega_n_rad_s": d.omega_n_rad_s, "extra_scale": d.extra_scale,
            "poles": [pair(p) for p in d.poles()], "K": list(e.K), "metrics": finite(e.metrics),
            "broken": e.broken, "feasible": e.feasible}


def evaluate_chunk(controller: str, designs: list[Design], cons: Constraints) -> list[dict[str, Any]]:
    """In a design worker: the cells, compact (values rounded to what the sensors and the eye resolve)."""
    cells = []
    for e in evaluate(designs, controller, cons=cons):  # type: ignore[arg-type]
        cells.append({"m": {k: (None if not math.isfinite(v) else round(v, 4)) for k, v in e.metrics.items()},
                      "b": e.broken,  # (Python complexes: round() of numpy's floats cost 10 times more)
                      "p": [[round(p.real, 4), round(p.imag, 4)] for p in e.design.poles().tolist()]})
    return cells


def evaluate_pins(controller: str, base: Design, x: GridAxis, y: GridAxis, cons: Constraints) -> list[dict[str, Any]]:
    """The report's designs of this controller, each run exactly, and where they fall on the map."""
    pins = []
    for name, (ctl, poles) in REPORT_DESIGNS.items():
        if ctl != controller:
            continue
        own = design_of(poles)
        (e,) = evaluate([own], ctl, cons=cons)
        on_map = design_of(poles, base.extra_poles)
        col, row = locate(on_map, x, y)
        pins.append({"name": name, "x": getattr(on_map, x.param), "y": getattr(on_map, y.param),
                     "col": col, "row": row, **out(e)})
    return pins


@router.post("/explore", response_class=StreamingResponse,
             responses={200: {"content": {"application/x-ndjson": {}},
                              "description": "newline-delimited JSON: a 'map' line, 'cells' lines, a 'done' line"}})
async def explore(body: ExploreIn, request: Request) -> StreamingResponse:
    """A grid of designs over two parameters, each a twin run of the lab's test, streamed as cells arrive."""
    base = base_design(body.controller, body.base)
    with field_errors("x"):
        x = GridAxis(body.x.param, body.x.lo, body.x.hi, body.x.count)
    with field_errors("y"):
        y = GridAxis(body.y.param, body.y.lo, body.y.hi, body.y.count)
    with field_errors("base"):
        designs = grid_designs(base, x, y)
    cons = constraints(body.constraints)
    pinned = sum(ctl == body.controller for ctl, _ in REPORT_DESIGNS.values())
    within_budget(request, len(designs) + pinned, "x", f"a map of {len(designs)} cells")
    pool = request.app.state.pool
    t0 = time.perf_counter()
    pins = await pool.run(evaluate_pins, body.controller, base, x, y, cons)  # a full pool is a 503 here, cleanly
    size = max(1, math.ceil(len(designs) / CHUNKS))
    head = {"type": "map", "controller": body.controller, "metric": body.metric,
            "x": {"param": x.param, "values": x.values().tolist()}, "y": {"param": y.param, "values": y.values().tolist()},
            "cells": len(designs), "base": out_design(base), "constraints": body.constraints.model_dump(), "pins": pins}

    async def chunk(start: int) -> list[dict[str, Any]]:
        waited = 0
        while True:
            try:
                return await pool.run(evaluate_chunk, body.controller, designs[start : start + size], cons)
            except HTTPException as exc:
                waited += 1  # a pool that other requests keep full: wait a turn, up to ~20 s
                if exc.status_code != 503 or waited == 40:
                    raise
                await asyncio.sleep(0.5)

    async def lines() -> AsyncIterator[str]:
        yield json.dumps(finite(head)) + "\n"
        starts = list(range(0, len(designs), size))
        # one chunk ahead: the worker computes the next while this one is encoded and sent
        ahead = asyncio.ensure_future(chunk(starts[0]))
        try:
            for i, start in enumerate(starts):
                try:
                    cells = await ahead
                except HTTPException as exc:  # the stream has begun: why it ends goes in the stream
                    yield json.dumps({"type": "error", "status": exc.status_code, "detail": exc.detail}) + "\n"
                    return
                if i + 1 < len(starts):
                    ahead = asyncio.ensure_future(chunk(starts[i + 1]))
                yield json.dumps({"type": "cells", "start": start, "cells": cells,
                                  "progress": min(1.0, (start + len(cells)) / len(designs))}) + "\n"
        finally:
            ahead.cancel()  # a client gone mid-map: no more chunks for it
        yield json.dumps({"type": "done", "runs": len(designs) + len(pins),
                          "elapsed_s": round(time.perf_counter() - t0, 3)}) + "\n"

    return StreamingResponse(lines(), media_type="application/x-ndjson", headers={"Cache-Control": "no-store"})


def within_budget(request: Request, runs: int, field: str, what: str) -> None:
    """The CPU budget of every twin request (as for /api/simulate): 422 beyond it."""
    refuse_over_budget(runs * DURATION_S * RigConfig().sample_rate_hz, request.app.state.settings, field,
                       f"{what} is {runs} twin runs of {DURATION_S:g} s", "ask for fewer cells")


def out_design(d: Design) -> dict[str, Any]:
    return {"zeta": d.zeta, "omega_n_rad_s": d.omega_n_rad_s, "extra_scale": d.extra_scale,
            "extra_poles": [pair(p) for p in d.extra_poles]}


def tune(controller: str, base: Design, cons: Constraints) -> dict[str, Any]:
    t0 = time.perf_counter()
    r = autotune(controller, base, cons=cons)  # type: ignore[arg-type]
    return {"controller": controller, "best": out(r.best) if r.best else None, "limited_by": r.limited_by,
            "explanation": r.explanation, "faster_broken": r.faster_broken, "runs": r.runs,
            "elapsed_s": time.perf_counter() - t0}


@router.post("/autotune")
async def autotune_design(body: TuneIn, request: Request) -> TuneOut:
    """The feasible design with the shortest settling time on the twin, and what stops a faster one."""
    base = base_design(body.controller, body.base)
    within_budget(request, autotune_runs(), "controller", "auto-tune")
    result = await request.app.state.pool.run(tune, body.controller, base, constraints(body.constraints))
    if result["best"] is not None:
        result["best"] = EvaluatedOut(**result["best"])
    return TuneOut(**result)
