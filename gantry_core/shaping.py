"""Input shaping for crane anti-sway: the zero-vibration shapers of Singer and Seering.

The gantry is an overhead crane: the cart carries a payload that swings. An
input shaper turns a move's reference into a short train of steps whose
pendulum responses cancel, so the payload arrives without swinging.

* **ZV** (zero vibration): two impulses half a damped period apart; no
  residual vibration at the design frequency, but sensitive to errors in it.
* **ZVD** (zero vibration and derivative): three impulses over a period; also
  zero slope of the residual at the design frequency, so more robust.
* **EI** (extra-insensitive): three impulses over a period that allow a
  residual of ``V`` (5 % by default) at the design frequency and spread the
  frequencies it suppresses below ``V`` widest.

Sources: N. C. Singer and W. P. Seering, "Preshaping command inputs to reduce
system vibration", J. Dyn. Sys., Meas., Control 112 (1990) 76-82 (ZV, ZVD and
the residual vibration of eq. (3)); W. Singhose, W. Seering and N. Singer,
"Residual vibration reduction using vector diagrams to generate shaping
inputs", J. Mech. Design 116 (1994) 654-659 (EI).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError

ShaperKind = Literal["zv", "zvd", "ei"]
SHAPER_KINDS: tuple[ShaperKind, ...] = ("zv", "zvd", "ei")


@dataclass(frozen=True)
class Shaper:
    """A train of impulses: the step of a move is split into steps of ``amplitudes`` at ``times_s``.

    The amplitudes are positive and sum to 1, so a shaped move ends where the
    unshaped one does; the first impulse is at 0.
    """

    kind: str
    times_s: tuple[float, ...]
    amplitudes: tuple[float, ...]
    omega_rad_s: float  # the design frequency (undamped natural frequency of the swing)
    zeta: float  # and damping ratio

    @property
    def duration_s(self) -> float:
        """How much longer the shaped move takes than the unshaped one, s."""
        return self.times_s[-1]

    def reference(self, distance_m: float) -> list[tuple[float, float]]:
        """The shaped step of ``distance_m``: (time s, cart reference m) at each impulse.

        >>> zv(4.0, 0.0).reference(0.5)
        [(0.0, 0.25), (0.7853981633974483, 0.5)]
        """
        return [(t, distance_m * float(c)) for t, c in zip(self.times_s, np.cumsum(self.amplitudes), strict=True)]


def _check(omega_rad_s: float, zeta: float) -> None:
    if not (math.isfinite(omega_rad_s) and omega_rad_s > 0):
        raise ParameterError(f"omega_rad_s must be a finite frequency > 0 rad/s, got {omega_rad_s}")
    if not (math.isfinite(zeta) and 0 <= zeta < 1):
        raise ParameterError(f"zeta must be a damping ratio in [0, 1), got {zeta}")


def _k_and_half_period(omega_rad_s: float, zeta: float) -> tuple[float, float]:
    _check(omega_rad_s, zeta)
    root = math.sqrt(1 - zeta**2)
    return math.exp(-zeta * math.pi / root), math.pi / (omega_rad_s * root)


def zv(omega_rad_s: float, zeta: float = 0.0) -> Shaper:
    """The zero-vibration shaper (Singer and Seering 1990): ``[1, K] / (1 + K)`` at ``[0, T_d / 2]``.

    ``K = exp(-zeta pi / sqrt(1 - zeta^2))`` and ``T_d`` is the damped period.

    Examples
    --------
    >>> s = zv(4.7544, 0.0)
    >>> s.amplitudes, round(s.times_s[1], 4)
    ((0.5, 0.5), 0.6608)
    """
    K, half = _k_and_half_period(omega_rad_s, zeta)
    return Shaper("zv", (0.0, half), (1 / (1 + K), K / (1 + K)), omega_rad_s, zeta)


def zvd(omega_rad_s: float, zeta: float = 0.0) -> Shaper:
    """The zero-vibration-and-derivative shaper: ``[1, 2K, K^2] / (1 + K)^2`` at ``[0, T_d / 2, T_d]``.

    >>> zvd(4.7544).amplitudes
    (0.25, 0.5, 0.25)
    """
    K, half = _k_and_half_period(omega_rad_s, zeta)
    d = (1 + K) ** 2
    return Shaper("zvd", (0.0, half, 2 * half), (1 / d, 2 * K / d, K * K / d), omega_rad_s, zeta)


def ei(omega_rad_s: float, zeta: float = 0.0, insensitivity: float = 0.05) -> Shaper:
    """The extra-insensitive shaper: a residual of ``insensitivity`` (V) at the design frequency, the most
    robust three impulses that stay below it (Singhose, Seering and Singer 1994).

    Undamped it is ``[(1 + V) / 4, (1 - V) / 2, (1 + V) / 4]`` at ``[0, T / 2, T]``. Damped, no closed form is
    exact (the paper gives curve fits); this solves the shaper's own conditions with scipy's ``least_squares``
    from the undamped one: the residual is V at the design frequency with zero slope there, and zero at one
    frequency on each side.

    Examples
    --------
    >>> s = ei(4.7544)
    >>> [round(a, 4) for a in s.amplitudes], round(s.times_s[2], 4)
    ([0.2625, 0.475, 0.2625], 1.3216)
    >>> round(residual_vibration(ei(4.7544, 0.05), 4.7544, 0.05), 4)
    0.05
    """
    _check(omega_rad_s, zeta)
    V = insensitivity
    if not (math.isfinite(V) and 0 < V < 0.5):
        raise ParameterError(f"insensitivity must be a residual fraction in (0, 0.5), got {V}")
    T = 2 * math.pi / omega_rad_s
    # the undamped shaper, and its two zeros: cos(omega T / 2) = -(1 - V) / (1 + V)
    a, b = (1 + V) / 4, (1 - V) / 2
    zero = math.acos(-b / (2 * a)) * 2 / T
    x0 = np.array([a, a, T / 2, T, zero, 2 * omega_rad_s - zero])
    if zeta == 0.0:
        return Shaper("ei", (0.0, T / 2, T), (a, b, a), omega_rad_s, zeta)

    from scipy.optimize import least_squares  # here: a rig process imports gantry_core, and never needs this

    def conditions(p: NDArray[np.float64]) -> NDArray[np.float64]:
        a1, a3, t2, t3, w_lo, w_hi = p
        amps, times = np.array([a1, 1 - a1 - a3, a3]), np.array([0.0, t2, t3])
        h = 1e-6 * omega_rad_s
        slope = (residual_vibration_at(amps, times, omega_rad_s + h, zeta)
                 - residual_vibration_at(amps, times, omega_rad_s - h, zeta)) / (2 * h)
        lo, hi = _vector(amps, times, w_lo, zeta), _vector(amps, times, w_hi, zeta)
        return np.array([residual_vibration_at(amps, times, omega_rad_s, zeta) - V, slope * omega_rad_s,
                         lo.real, lo.imag, hi.real, hi.imag])

    sol = least_squares(conditions, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    a1, a3, t2, t3 = (float(v) for v in sol.x[:4])
    if not sol.success or np.max(np.abs(sol.fun)) > 1e-8 or min(a1, a3, 1 - a1 - a3) <= 0 or not 0 < t2 < t3:
        raise ParameterError(f"no extra-insensitive shaper for zeta = {zeta:g} and V = {V:g}: "
                             "use zvd, or a smaller damping ratio")
    return Shaper("ei", (0.0, t2, t3), (a1, 1 - a1 - a3, a3), omega_rad_s, zeta)


def design_shaper(kind: str, omega_rad_s: float, zeta: float = 0.0, insensitivity: float = 0.05) -> Shaper:
    """The shaper of ``kind`` for a swing of ``omega_rad_s`` and ``zeta``.

    Parameters
    ----------
    kind : {"zv", "zvd", "ei"}
        Zero vibration, zero vibration and derivative, or extra-insensitive.
    omega_rad_s : float
        The swing's undamped natural frequency, rad/s (the model's, or a free swing's).
    zeta : float
        Its damping ratio, in [0, 1).
    insensitivity : float
        EI only: the residual vibration allowed at ``omega_rad_s`` (a fraction, 0.05 = 5 %).

    Returns
    -------
    Shaper

    Examples
    --------
    >>> s = design_shaper("zvd", 4.7544)
    >>> s.kind, s.amplitudes, round(s.duration_s, 4)
    ('zvd', (0.25, 0.5, 0.25), 1.3216)
    """
    if kind == "zv":
        return zv(omega_rad_s, zeta)
    if kind == "zvd":
        return zvd(omega_rad_s, zeta)
    if kind == "ei":
        return ei(omega_rad_s, zeta, insensitivity)
    raise ParameterError(f"kind must be one of {', '.join(SHAPER_KINDS)}, got {kind!r}")


def _vector(amplitudes: NDArray[np.float64], times_s: NDArray[np.float64], omega_rad_s: float,
            zeta: float) -> complex:
    """Sum of the impulses' responses as phasors, weighted by their decay to the last impulse."""
    wd = omega_rad_s * math.sqrt(1 - zeta**2)
    decay = np.exp(-zeta * omega_rad_s * (times_s[-1] - times_s))
    return complex(np.sum(amplitudes * decay * np.exp(1j * wd * times_s)))


def residual_vibration_at(amplitudes: ArrayLike, times_s: ArrayLike, omega_rad_s: float, zeta: float) -> float:
    """Singer and Seering's eq. (3): the swing left by the impulses, as a fraction of one unit impulse's."""
    return abs(_vector(np.asarray(amplitudes, float), np.asarray(times_s, float), omega_rad_s, zeta))


def residual_vibration(shaper: Shaper, omega_rad_s: float, zeta: float | None = None) -> float:
    """The fraction of an unshaped move's swing that ``shaper`` leaves (Singer and Seering's eq. 3).

    0 at the design frequency for ZV and ZVD; the unshaped move it compares with is one step at the
    shaper's last impulse.

    Parameters
    ----------
    shaper : Shaper
    omega_rad_s : float
        The swing it acts on, rad/s (the actual pendulum's, not the design's).
    zeta : float, optional
        Its damping ratio; the design's by default.

    Examples
    --------
    >>> s = zv(4.7544)
    >>> round(residual_vibration(s, 4.7544), 12), round(residual_vibration(s, 1.2 * 4.7544), 4)
    (0.0, 0.309)
    """
    return residual_vibration_at(shaper.amplitudes, shaper.times_s, omega_rad_s,
                                 shaper.zeta if zeta is None else zeta)


def sensitivity(shaper: Shaper, ratios: Sequence[float]) -> list[float]:
    """The residual vibration against the actual over the design frequency (the robustness curve).

    Examples
    --------
    >>> [round(v, 3) for v in sensitivity(zvd(4.7544), [0.8, 1.0, 1.2])]
    [0.095, 0.0, 0.095]
    """
    return [residual_vibration(shaper, r * shaper.omega_rad_s) for r in ratios]
