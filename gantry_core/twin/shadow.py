"""The shadow twin: the model beside a running rig, fed with the very volts the rig applies.

Its residual (measured minus shadow, x_c and alpha) says whether the rig moves as its model does. Fed open
loop, any model drifts from any rig (the cart's position is neutrally stable), so the shadow is put back on
the rig's state every ``sync_s``: the residual is the model's error over at most that horizon. A pendulum
heavier or looser than the model's, a bump or a hand on the cart, a wrong calibration: each shows as a
residual beyond the bound. A tap the rig itself applies (the twin's) is applied to the shadow too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ..params import GantryParams
from . import _kernel as kn
from .config import RigConfig
from .simulate import _plant_args

# the bounds over the 1 s horizon: a pendulum 20 % heavier than the model's, tapped, is 2.4 mm and 0.12 deg off
# within the second; the twin's own residual is its encoders' quantisation (0.01 mm, 0.04 deg)
BOUND_X_M, BOUND_ALPHA_RAD = 1.0e-3, math.radians(0.5)


class ShadowTwin:
    """``step`` once per sample, in the loop: the residual of that sample, then the shadow moves on with v.

    >>> sh = ShadowTwin(GantryParams(), RigConfig())
    >>> sh.start((0.0, 0.0, 0.0, 0.0))
    >>> sh.step(0.0, 0.0, 1.0, lambda: (0.0, 0.0, 0.0, 0.0))  # the first sample: both at rest
    (0.0, 0.0)
    """

    def __init__(self, params: GantryParams, rig: RigConfig, sync_s: float = 1.0) -> None:
        self._phys, self._rv, _, self._A, self._B = _plant_args(params, rig, False)
        self.x = np.zeros(4)
        self.sync_n = max(1, round(sync_s * rig.sample_rate_hz))
        self._k = 0
        self.active = False
        self.last = (0.0, 0.0, 0.0)  # (t_s, x_c residual, alpha residual) of the last sample
        self._told = False

    def start(self, state: Sequence[float]) -> None:
        self.x[:] = np.asarray(state, dtype=float)
        self._k = 0
        self.active = True
        self._told = False

    def stop(self) -> None:
        self.active = False

    def tap(self, alpha_dot_rad_s: float) -> None:
        self.x[3] += alpha_dot_rad_s

    def step(self, x_m: float, alpha_rad: float, v: float,
             state_now: Callable[[], Sequence[float]]) -> tuple[float, float]:
        """(x_c, alpha) measured minus shadow at this sample; then the shadow is re-synced (every sync_n samples)
        to ``state_now()`` or advanced by one sample with v held, as the rig is."""
        rx, ra = x_m - float(self.x[0]), alpha_rad - float(self.x[1])
        self._k += 1
        if self._k >= self.sync_n:
            self._k = 0
            self.x[:] = np.asarray(state_now(), dtype=float)
        kn.plant_step(self.x, float(v), self._phys, self._rv, self._A, self._B)
        return rx, ra

    def alarm(self, t_s: float, rx: float, ra: float) -> str:
        """The sentence for a residual beyond the bounds, once per engagement ('' otherwise)."""
        self.last = (t_s, rx, ra)
        if self._told or (abs(rx) <= BOUND_X_M and abs(ra) <= BOUND_ALPHA_RAD):
            return ""
        self._told = True
        return (f"the rig moved unlike its model fed with the same volts (x_c {1e3 * rx:+.1f} mm, alpha "
                f"{math.degrees(ra):+.2f} deg off within 1 s): a loose or different pendulum, a bump or a hand on the "
                "cart, or a model that is not this rig's (calibrate it)")
