"""Analysis of what the user recorded: free swing (part i), sine tests (part ii), response metrics."""

from __future__ import annotations

import dataclasses
from typing import Any

from fastapi import APIRouter

from gantry_core import (
    LinearModel,
    coupled_mode,
    free_swing,
    frequency_response,
    pendulum_frequency,
    response_metrics,
    sine_response,
)

from ...errors import finite
from ...schemas.analysis import FreeSwingIn, MetricsIn, SineTestIn
from ..errors import field_errors

router = APIRouter(prefix="/api/analysis", tags=["analysis"])


@router.post("/free-swing")
def analyse_free_swing(body: FreeSwingIn) -> dict[str, Any]:
    """omega_p from the mean period between peaks (as the report), damping from the log decrement."""
    with field_errors("alpha_rad"):
        fs = free_swing(body.t_s, body.alpha_rad)
    model = LinearModel.from_params()
    theory = pendulum_frequency(model.params) if model.params else None
    return finite({"omega_p_rad_s": fs.omega_p_rad_s, "period_s": fs.period_s, "damping_ratio": fs.damping_ratio,
                   "peaks": len(fs.peak_times_s), "omega_p_theory_rad_s": theory,
                   "difference_pct": 100 * (fs.omega_p_rad_s - theory) / theory if theory else None})


@router.post("/sine")
def analyse_sine(body: SineTestIn) -> dict[str, Any]:
    """Steady-state |G| (rad/V, dB) and phase by a least-squares sine fit, beside the model's Bode value."""
    with field_errors("alpha_rad"):
        fit = sine_response(body.t_s, body.alpha_rad, body.omega_rad_s, amplitude_v=body.amplitude_v,
                            v=body.voltage_v, steady_after_s=body.steady_after_s)
    model = LinearModel.from_params()
    fr = frequency_response(model, [body.omega_rad_s])
    return finite(dataclasses.asdict(fit) | {"model_magnitude": float(fr.magnitude[0]),
                                             "model_magnitude_db": float(fr.magnitude_db[0]),
                                             "model_phase_deg": float(fr.phase_deg[0]),
                                             "omega_n_rad_s": coupled_mode(model)[0]})


@router.post("/metrics")
def analyse_metrics(body: MetricsIn) -> dict[str, Any]:
    """Rise, overshoot, peak and the three settling-time definitions of a recorded signal."""
    with field_errors("y"):
        m = response_metrics(body.t_s, body.y, body.y_final, body.band, body.disturbance_band)
    return finite(dataclasses.asdict(m))
