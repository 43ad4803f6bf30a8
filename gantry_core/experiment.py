"""Analysis of recorded experiments: the free swing of part (i), the sine tests of part (ii).

Works on any sample rate and on noisy, quantised encoder data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import AnalysisError
from .metrics import _record


@dataclass(frozen=True)
class FreeSwing:
    """Result of a free-swing analysis."""

    omega_p_rad_s: float  # 2 pi / mean period between peaks, as the report does
    period_s: float
    damping_ratio: float  # from the logarithmic decrement of the peak amplitudes
    peak_times_s: NDArray[np.float64]
    peak_amplitudes: NDArray[np.float64]


def free_swing(t: ArrayLike, alpha: ArrayLike, min_peaks: int = 3) -> FreeSwing:
    """Pendulum frequency and damping from a free-swing record (report part i).

    Peaks are found with scipy's ``find_peaks``; a prominence of half the swing
    keeps quantisation steps and noise from counting as peaks.

    Parameters
    ----------
    t : array_like
        Time, s.
    alpha : array_like
        Pendulum angle (any unit; the frequency does not depend on it).
    min_peaks : int
        Fewest peaks to accept (at least 2 for one period).

    Examples
    --------
    >>> t = np.arange(0, 20, 1e-3)
    >>> fs = free_swing(t, np.exp(-0.1 * t) * np.cos(4.75 * t))
    >>> round(fs.omega_p_rad_s, 3), round(fs.damping_ratio, 4)
    (4.75, 0.0212)
    """
    ta, ya = _record(t, alpha)
    y = ya - np.median(ya)
    swing = float(np.percentile(np.abs(y), 99)) if y.size else 0.0
    if ta.size < 10 or swing == 0.0:
        raise AnalysisError("the record has no swing to analyse (too short or constant)")
    dt = float(np.median(np.diff(ta)))
    from scipy.signal import find_peaks  # here: a rig process imports this module, and never needs it

    idx, _ = find_peaks(y, prominence=0.5 * swing, distance=max(1, int(0.1 / dt)))
    idx = idx[y[idx] > 0]
    if idx.size < max(2, min_peaks):
        raise AnalysisError(f"found {idx.size} swing peaks; need at least {max(2, min_peaks)} (record longer?)")
    times, amps = ta[idx], y[idx]
    period = float(np.mean(np.diff(times)))
    omega = 2.0 * math.pi / period
    # logarithmic decrement: slope of ln(amplitude) per cycle, least squares over all peaks
    delta = -float(np.polyfit(np.arange(idx.size), np.log(amps), 1)[0])
    zeta = delta / math.sqrt(4.0 * math.pi**2 + delta**2)
    return FreeSwing(omega, period, zeta, times, amps)


@dataclass(frozen=True)
class SineFit:
    """Steady-state amplitude and phase of a sine response at a known frequency."""

    omega_rad_s: float
    amplitude: float  # output amplitude (e.g. rad)
    input_amplitude_v: float
    gain: float  # amplitude / input_amplitude_v, e.g. rad/V
    gain_db: float
    phase_deg: float  # output phase minus input phase, in (-180, 180]
    offset: float
    residual_rms: float
    window_s: tuple[float, float]


def _fit(t: NDArray[np.float64], y: NDArray[np.float64], omega: float) -> tuple[float, float, float, float]:
    """Least-squares y = a sin(wt) + b cos(wt) + c; returns amplitude, phase (rad), offset, rms."""
    X = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    a, b, c = (float(v) for v in coef)
    rms = float(np.sqrt(np.mean((X @ coef - y) ** 2)))
    return math.hypot(a, b), math.atan2(b, a), c, rms


def sine_response(t: ArrayLike, y: ArrayLike, omega_rad_s: float, amplitude_v: float | None = None,
                  v: ArrayLike | None = None, steady_after_s: float | None = None) -> SineFit:
    """Steady-state gain and phase of a sine test by a least-squares sine fit (report part ii).

    Parameters
    ----------
    t, y : array_like
        Time (s) and the measured output (e.g. alpha in rad).
    omega_rad_s : float
        The driving frequency, rad/s.
    amplitude_v : float, optional
        Input amplitude, V, with the input ``amplitude_v * sin(omega t)``.
    v : array_like, optional
        The recorded voltage instead: it is fitted the same way and its
        amplitude and phase are the reference.
    steady_after_s : float, optional
        Start of the steady-state window; default the later half of the
        record, trimmed to a whole number of periods.

    Examples
    --------
    >>> t = np.arange(0, 30, 1e-3)
    >>> f = sine_response(t, 0.2 * np.sin(3 * t - 0.5), 3.0, amplitude_v=3.0)
    >>> round(f.gain, 4), round(f.phase_deg, 2)
    (0.0667, -28.65)
    """
    ta, ya = _record(t, y)
    if not (math.isfinite(omega_rad_s) and omega_rad_s > 0):
        raise AnalysisError(f"omega_rad_s must be > 0, got {omega_rad_s}")
    if (amplitude_v is None) == (v is None):
        raise AnalysisError("give exactly one of amplitude_v (the input sine's amplitude) or v (the recorded voltage)")
    start = float(ta[0] + 0.5 * (ta[-1] - ta[0])) if steady_after_s is None else float(steady_after_s)
    period = 2.0 * math.pi / omega_rad_s
    n_periods = math.floor((ta[-1] - start) / period)
    if n_periods < 1:
        raise AnalysisError(
            f"the steady-state window from {start:.2f} s holds less than one period ({period:.2f} s); record longer"
        )
    end = start + n_periods * period
    win = (ta >= start) & (ta <= end)
    if np.count_nonzero(win) < 8:
        raise AnalysisError("too few samples in the steady-state window")
    amp, ph, offset, rms = _fit(ta[win], ya[win], omega_rad_s)
    if v is not None:
        _, va = _record(t, v)
        amp_in, ph_in, _, _ = _fit(ta[win], va[win], omega_rad_s)
        if amp_in == 0:
            raise AnalysisError("the recorded voltage has no component at omega_rad_s")
    elif amplitude_v is not None:
        if not (math.isfinite(amplitude_v) and amplitude_v > 0):
            raise AnalysisError(f"amplitude_v must be > 0, got {amplitude_v}")
        amp_in, ph_in = float(amplitude_v), 0.0
    gain = amp / amp_in
    dphi = math.degrees(math.atan2(math.sin(ph - ph_in), math.cos(ph - ph_in)))
    return SineFit(omega_rad_s, amp, amp_in, gain, 20 * math.log10(gain) if gain > 0 else -math.inf,
                   dphi, offset, rms, (start, end))
