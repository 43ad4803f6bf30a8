"""The rig's model: parameters, A, B, C, D, eigenvalues, transfer function, frequencies."""

from __future__ import annotations

from fastapi import APIRouter

from gantry_core import (
    DERIVED_INFO,
    PARAMETER_INFO,
    AnalysisError,
    coupled_mode,
    eigenvalues,
    output_matrices,
    pendulum_frequency,
    transfer_function,
)

from ...schemas.common import ModelSelector, pair, resolve
from ...schemas.design import ModelOut
from ..errors import field_errors

router = APIRouter(prefix="/api/model", tags=["model"])


def describe(selector: ModelSelector | None) -> ModelOut:
    with field_errors("model" if selector is None else ""):
        model, params = resolve(selector)
    C, D = output_matrices("alpha", model.n_states)
    G = transfer_function(model)
    wn: float | None
    zeta: float | None
    try:
        wn, zeta = coupled_mode(model)
    except AnalysisError:
        wn = zeta = None
    table = None
    if params is not None:
        table = {name: {"value": value, "unit": PARAMETER_INFO[name][0], "meaning": PARAMETER_INFO[name][1]}
                 for name, value in params.as_dict().items()}
        table |= {name: {"value": value, "unit": DERIVED_INFO[name][0], "meaning": DERIVED_INFO[name][1] + " (derived)"}
                  for name, value in params.derived().items()}
    return ModelOut(
        params=table, A=model.A.tolist(), B=model.B.tolist(), C=C.tolist(), D=D.tolist(),
        eigenvalues=[pair(z) for z in eigenvalues(model)],
        transfer_function={"num": [float(c) for c in G.num[0][0]], "den": [float(c) for c in G.den[0][0]]},
        omega_p_rad_s=pendulum_frequency(params) if params is not None else None, omega_n_rad_s=wn, zeta=zeta,
    )


@router.get("")
def get_model() -> ModelOut:
    """The default rig: long pendulum, cart weight on."""
    return describe(None)


@router.post("")
def post_model(selector: ModelSelector) -> ModelOut:
    """A chosen rig (preset and overrides) or explicit A and B."""
    return describe(selector)
