"""The digital twin: a sampled, quantised, filtered, saturated and limited IP02 + SPG."""

from .config import (
    Balance,
    ConstantVoltage,
    ControllerSpec,
    IntegralTracker,
    Regulator,
    RigConfig,
    Scenario,
    SineVoltage,
    ZeroVoltage,
)
from .limits import check_gains, gain_bounds
from .moves import MoveResult, crane_mode, simulate_move
from .simulate import DesignResult, Event, SimulationResult, simulate, simulate_batch
from .stepper import DigitalController, Twin, TwinPlantCore

__all__ = [
    "Balance",
    "ConstantVoltage",
    "ControllerSpec",
    "DesignResult",
    "DigitalController",
    "Event",
    "IntegralTracker",
    "MoveResult",
    "Regulator",
    "RigConfig",
    "Scenario",
    "SimulationResult",
    "SineVoltage",
    "Twin",
    "TwinPlantCore",
    "ZeroVoltage",
    "check_gains",
    "crane_mode",
    "gain_bounds",
    "simulate",
    "simulate_batch",
    "simulate_move",
]
