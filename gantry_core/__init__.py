"""gantry_core: the Quanser IP02 cart-and-pendulum lab as a pure Python library.

Model (report eqs. 1-2), analysis (eqs. 9-14), controller design (pole
placement, the integral controller of eqs. 18-19, LQR), response metrics,
experiment analysis and the digital twin. No I/O, no server.

>>> from gantry_core import LinearModel, place_gains
>>> K = place_gains(LinearModel.from_params(), ["-1.8182+1.9067j", "-1.8182-1.9067j", -10, -20])
>>> [round(float(k), 1) for k in K]
[40.1, -64.0, 19.3, 2.2]
"""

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
    "SineFit",
    "bode",
    "closed_loop_poles",
    "coupled_mode",
    "design_matrices",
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
