"""Equations of motion (report eq. 1), their linearisation (eq. 2) and the state-space model.

State order everywhere: ``x = [x_c, alpha, xdot_c, alphadot]`` in m, rad, m/s, rad/s;
input: motor voltage ``v`` in V.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DimensionError
from .params import GantryParams

STATE_NAMES = ("x_c", "alpha", "xdot_c", "alphadot")
STATE_UNITS = ("m", "rad", "m/s", "rad/s")
Output = Literal["x_c", "alpha", "xdot_c", "alphadot"]


def motor_force(v: ArrayLike, xdot_c: ArrayLike, params: GantryParams) -> NDArray[np.float64]:
    """Force of the motor on the cart, N (the F_c of report eq. 1).

    Parameters
    ----------
    v : array_like
        Motor voltage, V.
    xdot_c : array_like
        Cart velocity, m/s (back-EMF).
    params : GantryParams

    Examples
    --------
    >>> round(float(motor_force(1.0, 0.0, GantryParams())), 4)
    1.7265
    """
    p = params
    return np.asarray(
        p.eta_g * p.K_g * p.eta_m * p.K_t * (np.asarray(v) * p.r_mp - p.K_g * p.K_m * np.asarray(xdot_c))
        / (p.R_m * p.r_mp**2),
        dtype=float,
    )


def dynamics(state: ArrayLike, v: ArrayLike, params: GantryParams) -> NDArray[np.float64]:
    """Time derivative of the state under the nonlinear model, report eq. (1).

    Parameters
    ----------
    state : array_like, shape (..., 4)
        ``[x_c, alpha, xdot_c, alphadot]`` in m, rad, m/s, rad/s.
    v : array_like, shape (...)
        Motor voltage, V.
    params : GantryParams

    Returns
    -------
    ndarray, shape (..., 4)
        ``[xdot_c, alphadot, xddot_c, alphaddot]``.

    Examples
    --------
    >>> dynamics([0, 0, 0, 0], 0.0, GantryParams()).tolist()
    [0.0, 0.0, 0.0, 0.0]
    """
    x = np.asarray(state, dtype=float)
    if x.shape[-1:] != (4,):
        raise DimensionError(f"state must have 4 entries [x_c, alpha, xdot_c, alphadot], got shape {x.shape}")
    p = params
    _, alpha, xd, ad = np.moveaxis(x, -1, 0)
    s, c = np.sin(alpha), np.cos(alpha)
    F_c = motor_force(v, xd, p)
    M, m, l, I = p.M_c, p.M_p, p.l_p, p.I_p
    den = (M + m) * I + M * m * l**2 + m**2 * l**2 * s**2
    xdd = (
        -(I + m * l**2) * p.B_eq * xd
        + m * l * p.B_p * c * ad
        + (m**2 * l**3 + I * m * l) * s * ad**2
        + (I + m * l**2) * F_c
        + m**2 * l**2 * p.g * c * s
    ) / den
    add = (
        m * l * c * p.B_eq * xd
        - (M + m) * p.B_p * ad
        - (M + m) * m * p.g * l * s
        - m**2 * l**2 * s * c * ad**2
        - m * l * c * F_c
    ) / den
    return np.stack(np.broadcast_arrays(xd, ad, xdd, add), axis=-1)


def state_matrices(params: GantryParams) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A (4x4) and B (4x1) of the model linearised about alpha = 0, report eq. (2).

    Examples
    --------
    >>> A, B = state_matrices(GantryParams())
    >>> round(float(A[3, 1]), 3), round(float(B[2, 0]), 4)
    (-26.11, 1.5304)
    """
    p = params
    M, m, l, I = p.M_c, p.M_p, p.l_p, p.I_p
    den = (M + m) * I + M * m * l**2
    J = I + m * l**2
    b_total = p.B_eq + p.back_emf_damping  # F_c = a v - b_emf xdot_c folds into the damping
    a = p.force_per_volt
    A = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, m**2 * l**2 * p.g / den, -J * b_total / den, m * l * p.B_p / den],
            [0.0, -(M + m) * m * p.g * l / den, m * l * b_total / den, -(M + m) * p.B_p / den],
        ]
    )
    B = np.array([[0.0], [0.0], [J * a / den], [-m * l * a / den]])
    return A, B


def output_matrices(output: Output | int = "alpha", n_states: int = 4) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """C (1 x n) and D (1x1) selecting one state as the output (eq. 8 for alpha).

    Examples
    --------
    >>> output_matrices("alpha")[0].tolist()
    [[0.0, 1.0, 0.0, 0.0]]
    """
    index = output if isinstance(output, int) else (STATE_NAMES.index(output) if output in STATE_NAMES else -1)
    if not 0 <= index < n_states:
        raise DimensionError(
            f"output must be one of {', '.join(STATE_NAMES)} or an index 0-{n_states - 1}, got {output!r}"
        )
    C = np.zeros((1, n_states))
    C[0, index] = 1.0
    return C, np.zeros((1, 1))


def _matrix(value: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=float, ndmin=2)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be a matrix of numbers: {exc}") from None
    if arr.ndim != 2:
        raise DimensionError(f"{name} must be two-dimensional, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DimensionError(f"{name} must hold finite numbers (no NaN or infinity)")
    return arr


@dataclass(frozen=True)
class LinearModel:
    """A single-input linear model ``x' = A x + B v`` with n states.

    Build it from parameters (:meth:`from_params`) or from explicit matrices,
    e.g. the report's printed A and B.

    Examples
    --------
    >>> LinearModel.from_params().n_states
    4
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    params: GantryParams | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        A, B = _matrix(self.A, "A"), _matrix(self.B, "B")
        if B.shape[0] == 1 and B.shape[1] == A.shape[0] and A.shape[0] > 1:
            B = B.T  # a row given for the input column
        if A.shape[0] != A.shape[1]:
            raise DimensionError(f"A must be square, got shape {A.shape}")
        if B.shape != (A.shape[0], 1):
            raise DimensionError(f"B must be a column of {A.shape[0]} entries (one input), got shape {B.shape}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)

    @classmethod
    def from_params(cls, params: GantryParams | None = None) -> LinearModel:
        """The linearised rig model of report eq. (2)."""
        p = params if params is not None else GantryParams()
        A, B = state_matrices(p)
        return cls(A, B, p)

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])
