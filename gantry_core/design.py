"""Controller design: poles from specifications, pole placement, LQR, closed-loop poles.

Two controllers, as in the report:

* the regulator (part iii): ``v = -K x`` on the 4 states;
* the integral controller (part iv, eqs. 18-19): a fifth state
  ``x_5' = u - x_c`` integrates the position error to the reference ``u`` (m),
  and ``v = -K [x; x_5]``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DimensionError, InvalidPolesError, NotControllableError
from .model import LinearModel

Controller = Literal["regulator", "integral"]
PoleLike = complex | float | int | str | Sequence[float]



def parse_pole(value: PoleLike, name: str = "pole") -> complex:
    """One pole from a number, an ``[re, im]`` pair or a string like ``"-1.82+1.91j"`` (or ``i``).

    Examples
    --------
    >>> parse_pole("-1.82+1.91i"), parse_pole([-2, 2]), parse_pole(-10)
    ((-1.82+1.91j), (-2+2j), (-10+0j))
    """
    if isinstance(value, bool):
        raise InvalidPolesError(f"{name} must be a number, an [re, im] pair or a string like '-1.8+1.9j', got {value!r}")
    if isinstance(value, (int, float, complex)):
        pole = complex(value)
    elif isinstance(value, str):
        text = value.strip().replace(" ", "").replace("i", "j").replace("J", "j")
        try:
            pole = complex(text)
        except ValueError:
            raise InvalidPolesError(
                f"{name} {value!r} is not a complex number; write it like -1.82+1.91j or -10"
            ) from None
    elif isinstance(value, Sequence) and len(value) == 2 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        pole = complex(float(value[0]), float(value[1]))
    else:
        raise InvalidPolesError(f"{name} must be a number, an [re, im] pair or a string like '-1.8+1.9j', got {value!r}")
    if not (math.isfinite(pole.real) and math.isfinite(pole.imag)):
        raise InvalidPolesError(f"{name} must be finite, got {value!r}")
    return pole


def validate_poles(poles: Iterable[PoleLike], n: int) -> NDArray[np.complex128]:
    """Check that poles are n finite, left-half-plane values closed under conjugation.

    Returns the poles as a complex array, each pair ordered ``+im`` then ``-im``.

    Examples
    --------
    >>> validate_poles(["-1+2j", "-1-2j", -3], 3).tolist()
    [(-1+2j), (-1-2j), (-3+0j)]
    """
    ps = np.array([parse_pole(p, f"pole {i + 1}") for i, p in enumerate(poles)], dtype=complex)
    if ps.size != n:
        raise InvalidPolesError(f"expected {n} poles for this controller, got {ps.size}")
    for p in ps:
        if p.real >= 0:
            where = "on the imaginary axis" if p.real == 0 else "in the right half-plane"
            raise InvalidPolesError(f"pole {_fmt(p)} is {where}: every pole needs a negative real part")
    tol = 1e-8 * max(1.0, float(np.abs(ps).max()))
    unmatched = list(ps[np.abs(ps.imag) > tol])
    while unmatched:
        p = unmatched.pop(0)
        partners = [i for i, q in enumerate(unmatched) if abs(q - p.conjugate()) <= 1e-6 * max(1.0, abs(p))]
        if not partners:
            raise InvalidPolesError(f"poles must come in conjugate pairs: {_fmt(p)} has no partner {_fmt(p.conjugate())}")
        unmatched.pop(partners[0])
    ps = np.where(np.abs(ps.imag) <= tol, ps.real + 0j, ps)
    return ps


def _fmt(p: complex) -> str:
    return f"{p.real:g}{p.imag:+g}j" if p.imag else f"{p.real:g}"


@dataclass(frozen=True)
class PoleSpec:
    """Damping ratio, natural frequency (rad/s) and poles meeting a specification."""

    zeta: float
    omega_n_rad_s: float
    poles: NDArray[np.complex128]


def poles_from_spec(overshoot_pct: float, settling_time_s: float, extra_poles: Iterable[PoleLike] = ()) -> PoleSpec:
    """Dominant pair from percent overshoot and a 2 % settling time, plus extra poles.

    ``zeta = -ln(OS) / sqrt(pi^2 + ln(OS)^2)`` and, by the 2 % rule
    ``settling_time = 4 / (zeta omega_n)``, ``omega_n = 4 / (zeta settling_time)``.

    Parameters
    ----------
    overshoot_pct : float
        Percent overshoot, strictly between 0 and 100.
    settling_time_s : float
        Settling time (2 % rule), s, > 0.
    extra_poles : iterable
        Further poles (e.g. ``[-10, -20]``), appended after the pair.

    Examples
    --------
    >>> spec = poles_from_spec(5, 2.2)
    >>> round(spec.zeta, 4), round(spec.omega_n_rad_s, 4), complex(spec.poles[0]).imag > 0
    (0.6901, 2.6346, True)
    """
    if not (isinstance(overshoot_pct, (int, float)) and 0 < overshoot_pct < 100):
        raise InvalidPolesError(f"overshoot_pct must be between 0 and 100 (exclusive), got {overshoot_pct}")
    if not (isinstance(settling_time_s, (int, float)) and math.isfinite(settling_time_s) and settling_time_s > 0):
        raise InvalidPolesError(f"settling_time_s must be a finite time > 0 s, got {settling_time_s}")
    ln_os = math.log(overshoot_pct / 100.0)
    zeta = -ln_os / math.sqrt(math.pi**2 + ln_os**2)
    omega_n = 4.0 / (zeta * settling_time_s)
    wd = omega_n * math.sqrt(1.0 - zeta**2)
    pair = [complex(-zeta * omega_n, wd), complex(-zeta * omega_n, -wd)]
    extra = list(extra_poles)
    poles = validate_poles(pair + extra, 2 + len(extra))
    return PoleSpec(zeta, omega_n, poles)


def integral_augment(model: LinearModel) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A_i, B_i of the integral controller, report eqs. (18)-(19): ``x_5' = u - x_c``.

    Examples
    --------
    >>> Ai, Bi = integral_augment(LinearModel.from_params())
    >>> Ai.shape, Ai[4].tolist()
    ((5, 5), [-1.0, 0.0, 0.0, 0.0, 0.0])
    """
    n = model.n_states
    Ai = np.zeros((n + 1, n + 1))
    Ai[:n, :n] = model.A
    Ai[n, 0] = -1.0
    Bi = np.vstack([model.B, [[0.0]]])
    return Ai, Bi


def design_matrices(model: LinearModel, controller: Controller) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The (A, B) that a controller's gains act on: the model's, or the augmented ones.

    Examples
    --------
    >>> design_matrices(LinearModel.from_params(), "integral")[1].shape
    (5, 1)
    """
    if controller == "regulator":
        return model.A, model.B
    if controller == "integral":
        return integral_augment(model)
    raise DimensionError(f"controller must be 'regulator' or 'integral', got {controller!r}")


def _check_controllable(A: NDArray[np.float64], B: NDArray[np.float64]) -> None:
    Wc = ct.ctrb(A, B)
    s = np.linalg.svd(Wc, compute_uv=False)
    rank = int(np.sum(s > s[0] * 1e-10)) if s[0] > 0 else 0
    if rank < A.shape[0]:
        raise NotControllableError(
            f"the model is not controllable: its controllability matrix has rank {rank} of {A.shape[0]}, "
            "so no gain can place every pole"
        )


def place_gains(model: LinearModel, poles: Iterable[PoleLike], controller: Controller = "regulator") -> NDArray[np.float64]:
    """State-feedback gains K placing the closed-loop poles (``v = -K x``).

    python-control's ``place`` (scipy's ``place_poles``) refuses a pole repeated
    more often than the number of inputs (one here), so a set with repeated
    poles goes to Ackermann's formula (``control.acker``), exact for one input.

    Parameters
    ----------
    model : LinearModel
    poles : iterable of pole-like
        n poles (4 for the regulator, 5 for the integral controller).
    controller : {"regulator", "integral"}

    Returns
    -------
    ndarray, shape (n,)

    Examples
    --------
    >>> K = place_gains(LinearModel.from_params(), ["-1.8182+1.9067j", "-1.8182-1.9067j", -10, -20])
    >>> [round(float(k), 2) for k in K]
    [40.13, -63.95, 19.3, 2.17]
    """
    A, B = design_matrices(model, controller)
    ps = validate_poles(poles, A.shape[0])
    _check_controllable(A, B)
    repeated = any(
        np.sum(np.abs(ps - p) <= 1e-6 * max(1.0, abs(p))) > B.shape[1] for p in ps
    )
    K = ct.acker(A, B, ps) if repeated else ct.place(A, B, ps)
    return np.asarray(K, dtype=float).reshape(-1)


def lqr_gains(model: LinearModel, Q: ArrayLike, R: ArrayLike, controller: Controller = "regulator") -> NDArray[np.float64]:
    """Optimal gains minimising the integral of ``x'Qx + v'Rv`` (python-control's ``lqr``).

    Parameters
    ----------
    Q : array_like, shape (n, n)
        Symmetric positive semi-definite state weight (n = 4 or 5).
    R : array_like, shape (1, 1) or scalar
        Positive input weight.

    Examples
    --------
    >>> K = lqr_gains(LinearModel.from_params(), np.diag([10, 10, 0, 0]), 1)
    >>> K.shape
    (4,)
    """
    A, B = design_matrices(model, controller)
    n = A.shape[0]
    try:
        Qm = np.array(Q, dtype=float, ndmin=2)
        Rm = np.array(R, dtype=float, ndmin=2)
    except (TypeError, ValueError):
        raise DimensionError(f"Q must be an {n}x{n} matrix of numbers and R one number (rows of equal length)") from None
    if Qm.shape != (n, n):
        raise DimensionError(f"Q must be {n}x{n} for the {controller} controller, got shape {Qm.shape}")
    if Rm.shape != (1, 1):
        raise DimensionError(f"R must be 1x1 (one input), got shape {Rm.shape}")
    if not (np.all(np.isfinite(Qm)) and np.all(np.isfinite(Rm))):
        raise DimensionError("Q and R must hold finite numbers")
    if not np.allclose(Qm, Qm.T, atol=1e-12 * max(1.0, np.abs(Qm).max())):
        raise DimensionError("Q must be symmetric")
    if np.linalg.eigvalsh(Qm).min() < -1e-10 * max(1.0, np.abs(Qm).max()):
        raise DimensionError("Q must be positive semi-definite")
    if Rm[0, 0] <= 0:
        raise DimensionError(f"R must be > 0, got {Rm[0, 0]}")
    _check_controllable(A, B)
    try:
        K, _, _ = ct.lqr(A, B, Qm, Rm)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DimensionError(f"LQR has no stabilising solution for this Q and R: {exc}") from None
    return np.asarray(K, dtype=float).reshape(-1)


def closed_loop_poles(model: LinearModel, K: ArrayLike, controller: Controller = "regulator") -> NDArray[np.complex128]:
    """Eigenvalues of ``A - B K`` (or of the augmented loop), sorted by real then imaginary part.

    Examples
    --------
    >>> cl = closed_loop_poles(LinearModel.from_params(), [40.13, -63.95, 19.30, 2.16])
    >>> round(float(cl[0].real), 1)
    -20.0
    """
    A, B = design_matrices(model, controller)
    Kv = np.asarray(K, dtype=float).reshape(-1)
    if Kv.size != A.shape[0]:
        raise DimensionError(f"K must have {A.shape[0]} entries for the {controller} controller, got {Kv.size}")
    if not np.all(np.isfinite(Kv)):
        raise DimensionError("K must hold finite numbers")
    ev = np.linalg.eigvals(A - B @ Kv[None, :]).astype(complex)
    return ev[np.lexsort((ev.imag, ev.real))]
