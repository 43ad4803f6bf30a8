"""Response metrics of a recorded or simulated signal ``y(t)``.

Settling time has three definitions here, named for what they are (see
``ip02-spg.md``); each takes its band as a fraction:

* :func:`settling_time_peak_error` — MATLAB ``stepinfo`` up to R2021a, which the
  report used: settled once ``abs(y - y_final)`` stays within ``band`` times the
  *peak* of that error;
* :func:`settling_time_initial_final` — MATLAB R2021b+ and python-control's
  ``step_info``: the band is ``band * abs(y_final - y_init)``;
* :func:`settling_time_disturbance` — for a disturbance response about zero:
  settled once ``abs(y)`` stays within ``band`` times its peak.

A degenerate record (constant, too short, ``y_final == y_init``) gives NaN with a
reason (:class:`Metric`), never an exception or a silent default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DimensionError


class Metric(NamedTuple):
    """A value and, when the value is NaN, the reason why."""

    value: float
    reason: str | None = None


_NAN_SHORT = Metric(math.nan, "the record is too short (fewer than 3 samples)")


def _record(t: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    ta = np.asarray(t, dtype=float).reshape(-1)
    ya = np.asarray(y, dtype=float).reshape(-1)
    if ta.shape != ya.shape:
        raise DimensionError(f"t and y must have the same length, got {ta.size} and {ya.size}")
    if not (np.all(np.isfinite(ta)) and np.all(np.isfinite(ya))):
        raise DimensionError("t and y must hold finite numbers")
    if ta.size > 1 and np.any(np.diff(ta) < 0):
        raise DimensionError("t must be non-decreasing")
    return ta, ya


def _no_step(span: float, y: NDArray[np.float64], y0: float) -> bool:
    """A change from y_init to y_final that is nothing beside the signal's swing (e.g. 1e-9 after a tap)."""
    return abs(span) <= 1e-6 * float(np.max(np.abs(y - y0)))


def _settled_after(t: NDArray[np.float64], err: NDArray[np.float64], threshold: float) -> float:
    """First time after which ``err`` stays <= threshold, interpolated between samples."""
    outside = np.nonzero(err > threshold)[0]
    if outside.size == 0:
        return float(t[0])
    i = int(outside[-1])
    if i == t.size - 1:
        return math.nan
    # linear interpolation of the crossing between samples i and i + 1
    e0, e1 = err[i], err[i + 1]
    frac = (e0 - threshold) / (e0 - e1) if e0 != e1 else 1.0
    return float(t[i] + frac * (t[i + 1] - t[i]))


def _final_time(t: NDArray[np.float64], err: NDArray[np.float64], threshold: float, what: str) -> Metric:
    ts = _settled_after(t, err, threshold)
    if math.isnan(ts):
        return Metric(math.nan, f"{what}: the signal is still outside the band at the end of the record")
    return Metric(ts)


def settling_time_peak_error(t: ArrayLike, y: ArrayLike, y_final: float | None = None, band: float = 0.02) -> Metric:
    """Settling time, s, with the band relative to the peak error (MATLAB <= R2021a ``stepinfo``).

    Parameters
    ----------
    t, y : array_like
        Time (s) and signal.
    y_final : float, optional
        Final value; default the last sample. The report used 0.5 (deg).
    band : float
        Fraction of ``max(abs(y - y_final))``; the report used 0.05.

    Examples
    --------
    >>> t = np.linspace(0, 10, 1001)
    >>> round(settling_time_peak_error(t, np.exp(-t), y_final=0.0).value, 2)
    3.91
    """
    ta, ya = _record(t, y)
    if ta.size < 3:
        return _NAN_SHORT
    yf = float(ya[-1]) if y_final is None else float(y_final)
    err = np.abs(ya - yf)
    peak = float(err.max())
    if peak == 0.0:
        return Metric(math.nan, "the signal is constant at y_final, so the peak error is 0 and no band exists")
    return _final_time(ta, err, band * peak, "peak-error band")


def settling_time_initial_final(t: ArrayLike, y: ArrayLike, y_final: float | None = None, band: float = 0.02) -> Metric:
    """Settling time, s, with the band relative to ``abs(y_final - y_init)`` (MATLAB R2021b+, python-control).

    Examples
    --------
    >>> t = np.linspace(0, 10, 1001)
    >>> round(settling_time_initial_final(t, 1 - np.exp(-t), y_final=1.0).value, 2)
    3.91
    >>> settling_time_initial_final(t, np.exp(-t) * np.sin(t), y_final=0.0).reason[:32]
    'y_final equals the initial value'

    """
    ta, ya = _record(t, y)
    if ta.size < 3:
        return _NAN_SHORT
    yf = float(ya[-1]) if y_final is None else float(y_final)
    span = abs(yf - float(ya[0]))
    if span == 0.0 or _no_step(span, ya, float(ya[0])):
        return Metric(
            math.nan,
            "y_final equals the initial value (as for a disturbance response that returns to 0), "
            "so the initial-to-final band is 0; use the disturbance or peak-error definition",
        )
    return _final_time(ta, np.abs(ya - yf), band * span, "initial-to-final band")


def settling_time_disturbance(t: ArrayLike, y: ArrayLike, band: float = 0.05, reference: float = 0.0) -> Metric:
    """Settling time, s, after a disturbance: ``abs(y - reference)`` stays within ``band`` of its peak.

    Examples
    --------
    >>> t = np.linspace(0, 10, 10001)
    >>> round(settling_time_disturbance(t, np.exp(-t) * np.sin(5 * t)).value, 2)
    2.98
    """
    ta, ya = _record(t, y)
    if ta.size < 3:
        return _NAN_SHORT
    dev = np.abs(ya - reference)
    peak = float(dev.max())
    if peak == 0.0:
        return Metric(math.nan, "the signal never leaves the reference, so there is nothing to settle")
    return _final_time(ta, dev, band * peak, "disturbance band")


@dataclass(frozen=True)
class ResponseMetrics:
    """Metrics of one response; any NaN entry has its reason in ``reasons``."""

    y_initial: float
    steady_state: float
    peak: float
    peak_time_s: float
    overshoot_pct: float
    rise_time_s: float
    settling_time_peak_error_s: float
    settling_time_initial_final_s: float
    settling_time_disturbance_s: float
    reasons: dict[str, str] = field(default_factory=dict)


def response_metrics(t: ArrayLike, y: ArrayLike, y_final: float | None = None, band: float = 0.02,
                     disturbance_band: float = 0.05, rise_limits: tuple[float, float] = (0.1, 0.9)) -> ResponseMetrics:
    """Rise time, overshoot, peak, steady state and the three settling times of a record.

    Parameters
    ----------
    t, y : array_like
        Time (s) and signal (any unit).
    y_final : float, optional
        Steady-state value; default the last sample.
    band : float
        Band of the peak-error and initial-to-final settling times (fraction).
    disturbance_band : float
        Band of the disturbance settling time (fraction of the peak).
    rise_limits : (float, float)
        Fractions of the initial-to-final change that bound the rise time.

    Examples
    --------
    >>> t = np.linspace(0, 10, 2001)
    >>> m = response_metrics(t, 1 - np.exp(-t))
    >>> round(m.rise_time_s, 2), m.overshoot_pct
    (2.2, 0.0)
    """
    ta, ya = _record(t, y)
    reasons: dict[str, str] = {}
    nan = math.nan
    if ta.size < 3:
        reasons = {k: str(_NAN_SHORT.reason) for k in ("all",)}
        return ResponseMetrics(nan, nan, nan, nan, nan, nan, nan, nan, nan, reasons)
    y0 = float(ya[0])
    yf = float(ya[-1]) if y_final is None else float(y_final)
    span = yf - y0
    ipk = int(np.argmax(np.abs(ya - y0)))
    peak, peak_t = float(ya[ipk]), float(ta[ipk])

    if span == 0.0 or _no_step(span, ya, y0):
        overshoot = rise = nan
        reasons["overshoot_pct"] = reasons["rise_time_s"] = "y_final equals the initial value, so there is no step"
    else:
        overshoot = max(0.0, float(np.max((ya - yf) / span)) * 100.0)
        lo, hi = (y0 + rise_limits[0] * span, y0 + rise_limits[1] * span)
        past = (ya - lo) / span >= 0
        past_hi = (ya - hi) / span >= 0
        if past.any() and past_hi.any():
            rise = float(ta[int(np.argmax(past_hi))] - ta[int(np.argmax(past))])
        else:
            rise = nan
            reasons["rise_time_s"] = "the signal never reaches the upper rise limit"

    out = {}
    for key, metric in (
        ("settling_time_peak_error_s", settling_time_peak_error(ta, ya, yf, band)),
        ("settling_time_initial_final_s", settling_time_initial_final(ta, ya, yf, band)),
        ("settling_time_disturbance_s", settling_time_disturbance(ta, ya, disturbance_band)),
    ):
        out[key] = metric.value
        if metric.reason:
            reasons[key] = metric.reason
    return ResponseMetrics(y0, yf, peak, peak_t, overshoot, rise, reasons=reasons, **out)
