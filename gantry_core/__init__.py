"""gantry_core: the Quanser IP02 cart-and-pendulum lab as a pure Python library.

Model (report eqs. 1-2), analysis (eqs. 9-14), controller design (pole
placement, the integral controller of eqs. 18-19, LQR), response metrics,
experiment analysis and the digital twin. No I/O, no server.

>>> from gantry_core import LinearModel, place_gains
>>> K = place_gains(LinearModel.from_params(), ["-1.8182+1.9067j", "-1.8182-1.9067j", -10, -20])
>>> [round(float(k), 1) for k in K]
[40.1, -64.0, 19.3, 2.2]
"""

from typing import TYPE_CHECKING

from .errors import (
    AnalysisError,
    DimensionError,
    GantryError,
    InvalidPolesError,
    NotControllableError,
    ParameterError,
)
from .experiment import FreeSwing, SineFit, free_swing, sine_response
from .metrics import (
    Metric,
    ResponseMetrics,
    response_metrics,
    settling_time_disturbance,
    settling_time_initial_final,
    settling_time_peak_error,
)
from .model import STATE_NAMES, STATE_UNITS, LinearModel, dynamics, motor_force, output_matrices, state_matrices
from .params import DERIVED_INFO, PARAMETER_INFO, GantryParams
from .shaping import Shaper, design_shaper, residual_vibration

# The model's analysis and the controller design need python-control (with scipy.signal, about 1.8 s of CPU to
# import): they are imported when first asked for (PEP 562), so that a process that only steps the twin (a rig
# process, at every board session's start) never pays for them. ``from gantry_core import place_gains`` is the same.
_LAZY = {
    ".analysis": ("FrequencyResponse", "bode", "coupled_mode", "eigenvalues", "frequency_response",
                  "pendulum_frequency", "state_space", "transfer_function"),
    ".design": ("PoleSpec", "closed_loop_poles", "design_matrices", "integral_augment", "lqr_gains", "parse_pole",
                "place_gains", "poles_from_spec", "validate_poles"),
}
_HOME = {name: module for module, names in _LAZY.items() for name in names}

if TYPE_CHECKING:
    from .analysis import (
        FrequencyResponse,
        bode,
        coupled_mode,
        eigenvalues,
        frequency_response,
        pendulum_frequency,
        state_space,
        transfer_function,
    )
    from .design import (
        PoleSpec,
        closed_loop_poles,
        design_matrices,
        integral_augment,
        lqr_gains,
        parse_pole,
        place_gains,
        poles_from_spec,
        validate_poles,
    )


if not TYPE_CHECKING:  # to mypy the names are the imports above: a misspelt one is still an error

    def __getattr__(name: str) -> object:
        import importlib

        if f".{name}" in _LAZY:  # the submodule itself (gantry_core.design), as an eager import made it
            return importlib.import_module(f".{name}", __name__)
        module = _HOME.get(name)
        if module is None:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, __name__), name)
        globals()[name] = value
        return value

    def __dir__() -> list[str]:  # the lazy names too (a notebook's tab completion)
        return sorted({*globals(), *_HOME, *(m[1:] for m in _LAZY)})


__version__ = "0.1.0"

__all__ = [
    "DERIVED_INFO",
    "PARAMETER_INFO",
    "STATE_NAMES",
    "STATE_UNITS",
    "AnalysisError",
    "DimensionError",
    "FreeSwing",
    "FrequencyResponse",
    "GantryError",
    "GantryParams",
    "InvalidPolesError",
    "LinearModel",
    "Metric",
    "NotControllableError",
    "ParameterError",
    "PoleSpec",
    "ResponseMetrics",
    "Shaper",
    "SineFit",
    "bode",
    "closed_loop_poles",
    "coupled_mode",
    "design_matrices",
    "design_shaper",
    "dynamics",
    "eigenvalues",
    "free_swing",
    "frequency_response",
    "integral_augment",
    "lqr_gains",
    "motor_force",
    "output_matrices",
    "parse_pole",
    "pendulum_frequency",
    "place_gains",
    "poles_from_spec",
    "residual_vibration",
    "response_metrics",
    "settling_time_disturbance",
    "settling_time_initial_final",
    "settling_time_peak_error",
    "sine_response",
    "state_matrices",
    "state_space",
    "transfer_function",
    "validate_poles",
]
