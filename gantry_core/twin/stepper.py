"""Stepping interfaces: the same compiled plant and controller, advanced between calls.

* :class:`Twin` — plant and controller together, ``step(n)`` samples at a time.
* :class:`TwinPlantCore` — the plant alone (measure, apply a voltage): what a
  live session drives through its ``Plant`` protocol.
* :class:`DigitalController` — the controller alone (velocity filter, law,
  clamp, X_MAX), one measurement at a time: what a live session runs against
  the twin or the real board.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from ..params import GantryParams
from . import _kernel as kn
from .config import Balance, ControllerSpec, IntegralTracker, RigConfig, ZeroVoltage
from .simulate import Event, _events, _fresh_stats, _plant_args


class DigitalController:
    """The lab's digital controller, one sample at a time.

    Examples
    --------
    >>> from gantry_core.twin import Regulator
    >>> c = DigitalController(controller=Regulator([40.13, -63.95, 19.30, 2.16]))
    >>> [round(v, 4) for v in c.step(0.01, 0.0, 0.0)]
    [-0.4013, -0.4013]
    """

    def __init__(self, rig: RigConfig | None = None, controller: ControllerSpec | None = None,
                 params: GantryParams | None = None) -> None:
        self.rig = rig or RigConfig()
        self._params = params
        self._rig = self.rig.rig_vector(params)
        self._filt = self.rig.filter_vector()
        self._cs = np.zeros(kn.N_CS)
        self._res = np.zeros(4)
        self.controller: ControllerSpec = ZeroVoltage()
        self._ctrl = self.controller.vector()
        self.set_controller(controller or ZeroVoltage())

    def set_controller(self, controller: ControllerSpec, x_m: float = 0.0) -> None:
        """Switch the law; integral control engaged with the cart at ``x_m`` starts bumplessly
        (:meth:`IntegralTracker.integral_start`)."""
        if isinstance(controller, IntegralTracker) and controller != self.controller:
            self._cs[4] = controller.integral_start(x_m)
        elif isinstance(controller, Balance):
            self._cs[4] = 0.0  # armed: it engages when the pendulum is within its window of upright
        self.controller = controller
        self._ctrl = controller.vector()

    def step(self, x_m: float, alpha_rad: float, t_s: float) -> tuple[float, float]:
        """Commanded and applied voltage (V) for measured position (m) and angle (rad) at t_s."""
        kn.control(x_m, alpha_rad, 0.0, 0.0, t_s, self._ctrl, self._cs, self._filt, self._rig, self._res)
        return float(self._res[0]), float(self._res[1])

    @property
    def engaged(self) -> bool:
        """Whether a balance law has engaged (the pendulum came within its window of upright)."""
        return isinstance(self.controller, Balance) and bool(self._cs[4])

    @property
    def engaged_at_m(self) -> float | None:
        """Where the cart was (m) when a balance law engaged: the position it holds; None if none has."""
        return float(self._cs[7]) if self.engaged else None

    @property
    def velocity_estimates(self) -> tuple[float, float]:
        """Last estimates of xdot_c (m/s) and alphadot (rad/s)."""
        return float(self._res[2]), float(self._res[3])

    @property
    def tripped(self) -> bool:
        """Whether the travel window was left or the law broke (motor at 0 V until :meth:`reset_trip`)."""
        return bool(self._cs[5])

    @property
    def trip_kind(self) -> str:
        """Why it tripped: "" (not), "x_limit" (window left or about to be), "bad_command", "fall" (the balanced
        pendulum fell)."""
        return {0.0: "", 1.0: "x_limit", 2.0: "x_limit", 3.0: "bad_command", 4.0: "fall"}[float(self._cs[5])]

    def restart_filters(self) -> None:
        """Start the velocity filters again at rest on the next measurement: after a hand moved the twin's cart or
        pendulum in one sample (a jump the filters would read as a speed of metres per second for ~0.1 s)."""
        self._cs[6] = 0.0

    def reset_trip(self) -> None:
        """Clear the X_MAX latch and restart the filters and integrator."""
        self._cs[:] = 0.0

    def rearm(self, window_guard: bool = True) -> None:
        """Clear the travel window's latch alone (filters and integral kept), guarding the window or not.

        The latch is set whatever the law, at 0 V too: a cart coasting out of the window with the motor off
        leaves it set. A rig re-arms it when it hands the motor to a law it has just vetted from the present
        state; ``window_guard=False`` only for its own slow move back into the window from outside it.
        """
        self._cs[5] = 0.0
        self._rig = dataclasses.replace(self.rig, window_guard=window_guard).rig_vector(self._params)


class TwinPlantCore:
    """The twin's plant alone: encoder measurements out, a voltage in, one sample per call."""

    def __init__(self, params: GantryParams | None = None, rig: RigConfig | None = None,
                 hold_cart: bool = False, stream: int = 0) -> None:
        self.params = params or GantryParams()
        self.rig = rig or RigConfig()
        self._phys, self._rig, _, self._A, self._B = _plant_args(self.params, self.rig, hold_cart)
        self.x = np.zeros(4)
        self.k = 0
        self._stream = stream
        self._meas = np.zeros(2)
        self.last_end_stop = 0
        self._held_up = False

    @property
    def t_s(self) -> float:
        return self.k * self.rig.dt_s

    @property
    def hold_cart(self) -> bool:
        return bool(self._rig[12])

    @hold_cart.setter
    def hold_cart(self, value: bool) -> None:
        self._rig[12] = float(value)
        if value:
            self.x[2] = 0.0

    @property
    def held_up(self) -> bool:
        """Whether a hand holds the pendulum still (the inverted pendulum before its balance engages)."""
        return self._held_up

    def hold_up(self, alpha_rad: float | None, x_m: float | None = None) -> None:
        """A hand holds the pendulum still at ``alpha_rad`` (report eq. (1)'s angle: pi is upright), the cart at
        rest (slid by the other hand to ``x_m``, if given); the state then stays as it is, sample after sample,
        until ``hold_up(None)`` lets go (a motor at 0 V, as it is until a balance engages, keeps the cart
        still)."""
        if alpha_rad is None:
            self._held_up = False
            return
        if x_m is not None:
            self.x[0] = float(x_m)
        self.x[1], self.x[2], self.x[3] = float(alpha_rad), 0.0, 0.0
        self._held_up = True

    def measure(self) -> tuple[float, float]:
        """Quantised (and, if configured, noisy) cart position (m) and angle (rad) now."""
        kn.measure(self.x, self._rig, self._stream, self.k, self._meas)
        return float(self._meas[0]), float(self._meas[1])

    def apply(self, v: float) -> int:
        """Hold v (V) for one sample; returns -1/+1 if the cart hit the left/right end stop."""
        if self._held_up:
            self.k += 1
            self.last_end_stop = 0
            return 0
        hit = int(kn.plant_step(self.x, float(v), self._phys, self._rig, self._A, self._B))
        self.k += 1
        self.last_end_stop = hit
        return hit

    def tap(self, alpha_dot_rad_s: float) -> None:
        """An impulse on the pendulum: alphadot jumps by the given amount."""
        self.x[3] += alpha_dot_rad_s

    def release(self, alpha0_rad: float) -> None:
        """Hold the pendulum at an angle, at rest, and let go."""
        self.x[1], self.x[3] = alpha0_rad, 0.0


class Twin:
    """Plant and controller together, advanced ``n`` samples per :meth:`step`.

    Stepping in chunks gives exactly the samples of one long :func:`simulate`.

    Examples
    --------
    >>> from gantry_core.twin import SineVoltage
    >>> tw = Twin(SineVoltage(1.0, 3.0))
    >>> tw.step(100).shape, round(tw.t_s, 3)
    ((100, 7), 0.1)
    """

    def __init__(self, controller: ControllerSpec | None = None, params: GantryParams | None = None,
                 rig: RigConfig | None = None, alpha0_rad: float = 0.0, hold_cart: bool = False) -> None:
        self.rig = rig or RigConfig()
        self.plant = TwinPlantCore(params, self.rig, hold_cart)
        self.plant.release(alpha0_rad)
        self._filt = self.rig.filter_vector()
        self._cs = np.zeros(kn.N_CS)
        self.stats = _fresh_stats()
        self.controller = controller or ZeroVoltage()
        self._ctrl = self.controller.vector()

    @property
    def t_s(self) -> float:
        return self.plant.t_s

    def set_controller(self, controller: ControllerSpec) -> None:
        """Switch the law between steps (integral control starts bumplessly where the cart is)."""
        if isinstance(controller, IntegralTracker) and controller != self.controller:
            self._cs[4] = controller.integral_start(float(self.plant.x[0]))
        self.controller = controller
        self._ctrl = controller.vector()

    def tap(self, alpha_dot_rad_s: float) -> None:
        self.plant.tap(alpha_dot_rad_s)

    def step(self, n: int) -> NDArray[np.float64]:
        """Advance n samples; rows of ``t, x, alpha, x_meas, alpha_meas, v_cmd, v_applied``."""
        out = np.zeros((n, kn.N_OUT))
        p = self.plant
        kn.advance(n, p.k, p.x, self._cs, self.stats, self._ctrl, p._phys, p._rig, self._filt, p._A, p._B,
                   -1, 0.0, p._stream, 1, out)
        p.k += n
        return out

    def events(self) -> list[Event]:
        """Events so far (first saturation, X_MAX trip, end stop)."""
        return _events(self.stats, self.rig)

    @property
    def tripped(self) -> bool:
        return bool(self._cs[5]) or not math.isnan(self.stats[4])
