"""Design services: poles from specifications, gains (placement or LQR), Bode."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Request

from gantry_core import (
    AnalysisError,
    GantryParams,
    bode,
    closed_loop_poles,
    coupled_mode,
    frequency_response,
    lqr_gains,
    place_gains,
    poles_from_spec,
)
from gantry_core.design import Controller
from gantry_core.explore import window_centre
from gantry_core.sip import LQR_Q, LQR_R, sip_params, sip_rig, upright_model
from gantry_core.twin import Balance, ControllerSpec, IntegralTracker, Regulator, RigConfig, Scenario, simulate

from ...schemas.common import pair, resolve
from ...schemas.design import BodeIn, BodeOut, GainsIn, GainsOut, SpecIn, SpecOut
from ..errors import field_errors

router = APIRouter(prefix="/api", tags=["design"])


@router.post("/poles/from-spec")
def from_spec(body: SpecIn) -> SpecOut:
    """Dominant pair from % overshoot and 2 % settling time (4 / (zeta omega_n)), plus extra poles."""
    with field_errors("extra_poles"):
        spec = poles_from_spec(body.overshoot_pct, body.settling_time_s, body.extra_poles)
    return SpecOut(zeta=spec.zeta, omega_n_rad_s=spec.omega_n_rad_s, poles=[pair(p) for p in spec.poles])


def gain_warnings(model_params: GantryParams | None, K: np.ndarray, controller: str) -> list[str]:
    """What the twin predicts for the report's test of each controller: saturation, travel."""
    if model_params is None:
        return []
    rig = sip_rig() if controller == "balance" else RigConfig()
    mid = window_centre(rig)  # a tap run starts mid-window, after a centre (the explorer's test too)
    spec: ControllerSpec = (Regulator(tuple(K), mid) if controller == "regulator" else
                            Balance(tuple(K)) if controller == "balance" else IntegralTracker(tuple(K), 0.5))
    upright = np.pi if controller == "balance" else 0.0  # the inverted pendulum's tap is from upright
    scen = (Scenario(8.0, tap_alpha_dot_rad_s=np.pi / 2, tap_at_s=1.0 if upright else 0.0,
                     initial_state=(mid, upright, 0.0, 0.0))
            if controller in ("regulator", "balance") else Scenario(8.0))
    r = simulate(spec, scen, params=model_params, rig=rig, output_rate_hz=100.0)
    what = (f"a pi/2 rad/s tap from mid-window ({mid:.3f} m)" + (", balanced upright" if upright else "")
            if controller != "integral" else "a 0.5 m step from 0")
    out = []
    for e in r.events:
        out.append(f"twin prediction for {what}: {e.kind.replace('_', ' ')} at {e.t_s:.2f} s ({e.detail})")
    if r.metrics["voltage_std_last_2s_v"] > 0.5:
        out.append(f"twin prediction for {what}: the voltage chatters at rest "
                   f"(std {r.metrics['voltage_std_last_2s_v']:.2f} V): gains this large were erratic on hardware")
    return out


@router.post("/gains")
async def gains(body: GainsIn, request: Request) -> GainsOut:
    """State-feedback gains (v = -K x) for the regulator or the integral controller, with the twin's warnings."""
    return await request.app.state.pool.run(compute_gains, body)


def compute_gains(body: GainsIn) -> GainsOut:
    with field_errors("model"):
        model, params = resolve(body.model)
    law: Controller = "integral" if body.controller == "integral" else "regulator"  # the balance: 4 states too
    if body.controller == "balance":  # the inverted pendulum: the model about upright (gantry_core.sip)
        if params is not None or body.model is None:
            params = params if body.model is not None else sip_params()
            model = upright_model(params)
        if body.method == "lqr" and body.Q is None:
            body = body.model_copy(update={"Q": np.diag(LQR_Q).tolist(), "R": LQR_R if body.R is None else body.R})
    if body.method == "place":
        with field_errors("poles"):
            K = place_gains(model, body.poles or [], law)
    else:
        with field_errors("Q"):
            K = lqr_gains(model, body.Q or [], 0 if body.R is None else body.R, law)
    cl = closed_loop_poles(model, K, law)
    return GainsOut(controller=body.controller, K=K.tolist(), closed_loop_poles=[pair(p) for p in cl],
                    warnings=gain_warnings(params, K, body.controller) if model.n_states == 4 else [])


@router.post("/bode")
def bode_plot(body: BodeIn) -> BodeOut:
    """Magnitude (unit/V and dB) and phase (deg) of v -> output."""
    with field_errors("model"):
        model, _ = resolve(body.model)
    with field_errors("output"):
        if body.omega_rad_s is not None:
            fr = frequency_response(model, body.omega_rad_s, body.output)
        else:
            fr = bode(model, body.omega_min_rad_s or 0.1, body.omega_max_rad_s or 100.0, body.points, body.output)
    try:
        wn: float | None = coupled_mode(model)[0]
    except AnalysisError:
        wn = None
    return BodeOut(omega_rad_s=fr.omega_rad_s.tolist(), magnitude=fr.magnitude.tolist(),
                   magnitude_db=fr.magnitude_db.tolist(), phase_deg=fr.phase_deg.tolist(), omega_n_rad_s=wn)
