"""The other labs' design maps and auto-tune: the crane's shaper by the cart loop's speed, the inverted pendulum's
LQR weights. Each runs in the design worker pool under the one CPU budget of every twin request."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Request

from gantry_core.lab_maps import balance_map, best, crane_map
from gantry_core.twin import RigConfig

from ...schemas.lab_maps import BalanceMapIn, CraneMapIn, LogAxisIn, MapOut
from ..convert import refuse_over_budget

router = APIRouter(prefix="/api/explore", tags=["design"])
MOVE_S, BALANCE_S = 9.0, 8.0  # a crane move's run on the twin (its steps and the sway after), a tap's


def values(axis: LogAxisIn) -> list[float]:
    return [float(v) for v in np.geomspace(axis.lo, axis.hi, axis.count)]


@router.post("/crane")
async def crane(body: CraneMapIn, request: Request) -> MapOut:
    """The crane's map and its auto-tune: the fastest move that leaves at most sway_limit_deg of sway."""
    n = len(body.shapers) * body.kp.count
    refuse_over_budget(n * MOVE_S * RigConfig().sample_rate_hz, request.app.state.settings, "kp.count",
                       f"the map is {n} moves of the twin", "ask for fewer cells")
    return await request.app.state.pool.run(compute_crane, body)


def compute_crane(body: CraneMapIn) -> MapOut:
    cells = crane_map(body.shapers, values(body.kp), body.distance_m, sway_limit_deg=body.sway_limit_deg)
    return MapOut.of(cells, best(cells, "move_time_s"), "move_time_s")


@router.post("/balance")
async def balance(body: BalanceMapIn, request: Request) -> MapOut:
    """The inverted pendulum's map of LQR weights and its auto-tune: the balance that settles a pi/2 rad/s tap
    soonest, with margins to the fall, the window and chatter."""
    n = body.q_alpha.count * body.R.count
    refuse_over_budget(n * BALANCE_S * RigConfig().sample_rate_hz, request.app.state.settings, "R.count",
                       f"the map is {n} taps of the twin", "ask for fewer cells")
    return await request.app.state.pool.run(compute_balance, body)


def compute_balance(body: BalanceMapIn) -> MapOut:
    cells = balance_map(values(body.q_alpha), values(body.R))
    return MapOut.of(cells, best(cells, "alpha_settling_time_s"), "alpha_settling_time_s")
