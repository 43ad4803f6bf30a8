"""Analysis of the linear model: eigenvalues, natural frequencies, transfer functions, Bode."""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import AnalysisError, DimensionError
from .model import LinearModel, Output, output_matrices
from .params import GantryParams


def eigenvalues(model: LinearModel) -> NDArray[np.complex128]:
    """Eigenvalues of A, sorted by real part then imaginary part (eq. 13).

    Examples
    --------
    >>> ev = eigenvalues(LinearModel.from_params())
    >>> [round(float(e.real), 2) for e in ev]
    [-11.4, -0.17, -0.17, 0.0]
    """
    ev = np.linalg.eigvals(model.A).astype(complex)
    ev = np.where(np.abs(ev.imag) < 1e-12, ev.real + 0j, ev)
    return ev[np.lexsort((ev.imag, ev.real))]


def pendulum_frequency(params: GantryParams) -> float:
    """Natural frequency of the pendulum alone with the cart held, rad/s (eq. 11).

    Examples
    --------
    >>> round(pendulum_frequency(GantryParams()), 4)
    4.7544
    """
    p = params
    return math.sqrt(p.M_p * p.l_p * p.g / p.J_p)


def coupled_mode(model: LinearModel) -> tuple[float, float]:
    """Natural frequency (rad/s) and damping ratio of the lightest-damped complex pair (eq. 14).

    ``(s - p)(s - p*) = s^2 + 2 zeta omega_n s + omega_n^2``, so omega_n = abs(p) and
    zeta = -Re(p) / abs(p).

    Examples
    --------
    >>> wn, zeta = coupled_mode(LinearModel.from_params())
    >>> round(wn, 3), round(zeta, 4)
    (4.807, 0.0351)
    """
    ev = eigenvalues(model)
    pair = ev[ev.imag > 1e-9]
    if pair.size == 0:
        raise AnalysisError("A has no complex eigenvalue pair, so there is no oscillatory mode")
    zetas = -pair.real / np.abs(pair)
    p = pair[int(np.argmin(zetas))]
    return float(abs(p)), float(-p.real / abs(p))


def state_space(model: LinearModel, output: Output | int = "alpha") -> ct.StateSpace:
    """python-control state space with C, D selecting one output.

    Examples
    --------
    >>> state_space(LinearModel.from_params(), "x_c").C.tolist()
    [[1.0, 0.0, 0.0, 0.0]]
    """
    C, D = output_matrices(output, model.n_states)
    return ct.ss(model.A, model.B, C, D)


def transfer_function(model: LinearModel, output: Output | int = "alpha") -> ct.TransferFunction:
    """Transfer function v -> output in minimal form (eq. 9 for alpha), monic denominator.

    Examples
    --------
    >>> G = transfer_function(LinearModel.from_params())
    >>> [round(float(c), 2) for c in G.den[0][0]]
    [1.0, 11.74, 26.96, 263.38]
    """
    G = ct.minreal(ct.tf(state_space(model, output)), verbose=False)
    num, den = np.asarray(G.num[0][0], float), np.asarray(G.den[0][0], float)
    num = np.trim_zeros(np.where(np.abs(num) < 1e-10 * np.abs(num).max(initial=1.0), 0.0, num), "f")
    if num.size == 0:
        num = np.array([0.0])
    return ct.tf(num / den[0], den / den[0])


@dataclass(frozen=True)
class FrequencyResponse:
    """Magnitude (output unit per V, and dB) and phase (degrees) at each frequency (rad/s)."""

    omega_rad_s: NDArray[np.float64]
    magnitude: NDArray[np.float64]
    magnitude_db: NDArray[np.float64]
    phase_deg: NDArray[np.float64]


def frequency_response(model: LinearModel, omega_rad_s: ArrayLike, output: Output | int = "alpha") -> FrequencyResponse:
    """Frequency response v -> output at the given frequencies (python-control does the work).

    Parameters
    ----------
    omega_rad_s : array_like
        Positive, finite frequencies in rad/s.

    Examples
    --------
    >>> fr = frequency_response(LinearModel.from_params(), [3.0, 7.0])
    >>> [round(float(m), 3) for m in fr.magnitude]
    [0.063, 0.071]
    """
    w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
    if w.ndim != 1 or w.size == 0:
        raise DimensionError("omega_rad_s must be a non-empty list of frequencies")
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise DimensionError("omega_rad_s must hold finite frequencies > 0 rad/s")
    resp = ct.frequency_response(transfer_function(model, output), w)
    mag = np.asarray(resp.magnitude, float).reshape(-1)
    phase = np.degrees(np.unwrap(np.asarray(resp.phase, float).reshape(-1)))
    with np.errstate(divide="ignore"):
        mag_db = 20.0 * np.log10(mag)
    return FrequencyResponse(w, mag, mag_db, phase)


def bode(model: LinearModel, omega_min_rad_s: float = 0.1, omega_max_rad_s: float = 100.0,
         points: int = 400, output: Output | int = "alpha") -> FrequencyResponse:
    """Frequency response on ``points`` log-spaced frequencies between the two bounds, rad/s.

    Examples
    --------
    >>> fr = bode(LinearModel.from_params(), 1.0, 10.0, points=3)
    >>> [round(float(w), 3) for w in fr.omega_rad_s]
    [1.0, 3.162, 10.0]
    """
    if not (0 < omega_min_rad_s < omega_max_rad_s) or not math.isfinite(omega_max_rad_s):
        raise DimensionError("need 0 < omega_min_rad_s < omega_max_rad_s, both finite")
    if not 2 <= points <= 100_000:
        raise DimensionError(f"points must be between 2 and 100000, got {points}")
    w = np.logspace(math.log10(omega_min_rad_s), math.log10(omega_max_rad_s), int(points))
    return frequency_response(model, w, output)
