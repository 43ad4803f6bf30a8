"""Bounds on feedback gains that any law the rig can carry respects.

Why these bounds: the law sees the cart and the pendulum only through their
encoders, so the smallest change it can react to is one count. A gain whose
response to a single count (directly, or through the filtered derivative for
the velocity states) already exceeds the voltage limit turns quantisation
noise into full-scale bang-bang: no such design is honest, and a gain of
1e300 is a typing error, not a design. For the integral state the bound is one
count of error held for one second. The report's designs sit far inside
(Table 7, the most aggressive, uses a third of the alphadot bound and
under 2 % of the others).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from .config import RigConfig

STATE_NAMES = ("x_c", "alpha", "xdot_c", "alphadot", "x_5")
_DEFAULT = RigConfig()


def derivative_peak_per_unit_step(rig: RigConfig) -> float:
    """Largest output of the discrete velocity filter for a unit step of its input (1/s)."""
    f = rig.filter_vector()
    Ad, Bd, Cd, Dd = f[:4].reshape(2, 2), f[4:6], f[6:8], f[8]
    x, peak = np.zeros(2), 0.0
    for _ in range(int(2 * rig.sample_rate_hz)):  # 2 s: the filter's transient is ~0.1 s
        y = float(Cd @ x + Dd)
        x = Ad @ x + Bd
        peak = max(peak, abs(y))
    return peak


def gain_bounds(rig: RigConfig | None = None) -> NDArray[np.float64]:
    """Largest |K| for each state ``x_c, alpha, xdot_c, alphadot, x_5`` (V/m, V/rad, V s/m, V s/rad, V/(m s)).

    Examples
    --------
    >>> b = gain_bounds()
    >>> [f"{v:.3g}" for v in b]
    ['4.4e+05', '6.52e+03', '1.78e+04', '263', '4.4e+05']
    """
    rig = rig or _DEFAULT
    res_x = rig.K_EC or _DEFAULT.K_EC
    res_a = rig.K_EP or _DEFAULT.K_EP
    d = derivative_peak_per_unit_step(rig) if rig.velocity_filter else rig.sample_rate_hz
    v = rig.v_max
    return np.array([v / res_x, v / res_a, v / (res_x * d), v / (res_a * d), v / (res_x * 1.0)])


def check_gains(K: ArrayLike, rig: RigConfig | None = None) -> NDArray[np.float64]:
    """K as floats, or ParameterError naming the first gain that is not finite or beyond its bound."""
    Kv = np.asarray(K, dtype=float).reshape(-1)
    if Kv.size not in (4, 5):
        raise ParameterError(f"K must have 4 (regulator) or 5 (integral) gains, got {Kv.size}")
    bounds = gain_bounds(rig)
    for i, k in enumerate(Kv):
        if not np.isfinite(k):
            raise ParameterError(f"K[{i}] (on {STATE_NAMES[i]}) must be a finite number, got {k}")
        if abs(k) > bounds[i]:
            raise ParameterError(
                f"K[{i}] = {k:.4g} (on {STATE_NAMES[i]}) is beyond {bounds[i]:.4g}: at that gain one encoder count "
                f"alone would ask for more than the {(rig or _DEFAULT).v_max:g} V limit"
            )
    return Kv
