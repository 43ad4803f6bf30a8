"""Wire controllers and scenarios to gantry_core's twin objects (shared by simulate and sessions)."""

from __future__ import annotations

import math

from gantry_core.twin import ControllerSpec, IntegralTracker, Regulator, RigConfig, Scenario, SineVoltage, ZeroVoltage

from ..schemas.design import ControllerIn, FreeSwingIn, IntegralIn, RegulatorIn, ScenarioFields, SineIn
from ..settings import Settings
from .errors import field_errors, unprocessable


def controller_spec(c: ControllerIn, field: str = "controller", x_start_m: float = 0.0) -> tuple[ControllerSpec, float, bool]:
    """The twin controller, the release angle (rad) and whether the cart is held. A regulator holds the cart
    where the run starts (``x_start_m``), as the rig engages it where the cart is."""
    with field_errors(f"{field}.K"):
        if isinstance(c, RegulatorIn):
            return Regulator(tuple(float(k) for k in c.K), x_start_m), 0.0, False
        if isinstance(c, IntegralIn):
            return IntegralTracker(tuple(float(k) for k in c.K), c.target_m), 0.0, False
    if isinstance(c, SineIn):
        return SineVoltage(c.amplitude_v, c.omega_rad_s), 0.0, False
    if isinstance(c, FreeSwingIn):
        return ZeroVoltage(), math.radians(c.alpha0_deg), True
    raise unprocessable(field, "unknown controller type")


def rig_config(body: ScenarioFields, settings: Settings) -> RigConfig:
    return RigConfig(sample_rate_hz=body.sample_rate_hz, v_max=settings.v_max, x_max_m=settings.x_max_m,
                     plant="linear" if body.plant == "linear" else "nonlinear")


def start_x_m(body: ScenarioFields) -> float:
    return body.start.x_m if body.start is not None else 0.0


def scenario(body: ScenarioFields, alpha0_rad: float, hold_cart: bool, rig: RigConfig) -> Scenario:
    tap, start = body.tap, body.start
    if tap is not None and tap.at_s >= body.duration_s:
        raise unprocessable("tap.at_s", f"the tap at {tap.at_s:g} s falls after the run ends ({body.duration_s:g} s)")
    initial = None
    if start is not None:
        if hold_cart:
            raise unprocessable("start", "a free swing starts at rest from its release angle (controller.alpha0_deg) "
                                         "with the cart held: leave start out")
        lo, hi = rig.window_m
        if not lo < start.x_m < hi:
            raise unprocessable("start.x_m", f"the run must start inside the travel window {lo:+.3f} to {hi:+.3f} m, "
                                             f"got {start.x_m:g} m")
        initial = (start.x_m, start.alpha_rad, start.x_dot_m_s, start.alpha_dot_rad_s)
    return Scenario(duration_s=body.duration_s, alpha0_rad=alpha0_rad,
                    tap_alpha_dot_rad_s=tap.alpha_dot_rad_s if tap else 0.0, tap_at_s=tap.at_s if tap else 0.0,
                    hold_cart=hold_cart, initial_state=initial)


def check_budget(body: ScenarioFields, designs: int, settings: Settings) -> None:
    """Refuse up front what would take more than a few seconds of CPU."""
    refuse_over_budget(body.duration_s * body.sample_rate_hz * designs, settings,
                       "designs" if designs > 1 else "duration_s",
                       f"{designs} design(s) x {body.duration_s:g} s x {body.sample_rate_hz:g} Hz",
                       "shorten the run, lower the sample rate or send fewer designs")


def refuse_over_budget(steps: float, settings: Settings, field: str, what: str, fix: str) -> None:
    """The one CPU budget of every twin request (GANTRY_CPU_BUDGET_STEPS): a 422 naming ``field`` beyond it."""
    if steps > settings.cpu_budget_steps:
        raise unprocessable(field, f"{what} = {steps:.3g} simulated samples, over the limit of "
                                   f"{settings.cpu_budget_steps:.3g} per request (a few seconds of CPU); {fix}")
