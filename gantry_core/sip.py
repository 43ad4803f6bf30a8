"""The single inverted pendulum (SIP) on the IP02 cart: the model linearised about upright, and its balance law.

The rig is the same cart with the long pendulum mounted to stand up; the equations of motion are report eq. (1),
whose angle is measured from hanging down. Quanser's SIP courseware measures the angle from upright instead,
positive counter-clockwise (as the gantry's angle is): ``alpha_up = alpha - pi``, wrapped to (-pi, pi]. The
state here is ``[x_c, alpha_up, xdot_c, alphadot]``.

The courseware's numbers (``setup_ip02_sip.m``, Quanser 2012, "IP02 Single Inverted Pendulum (SIP) Control Lab:
design of a LQR position controller"): the LQR weights ``Q = diag(35, 350, 0.1, 0.1)`` and ``R = 0.02``
(its 'MANUAL' design), the pendulum's safety limit ``ALPHA_MAX = 20`` degrees, the cart's ``X_MAX = 0.3`` m from
mid-track, and the catch window of its self-erecting controller, ``epsilon = 10`` degrees, which this lab uses as
the window within which the balance engages.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from .model import LinearModel
from .params import GantryParams
from .twin.config import RigConfig

LQR_Q = (35.0, 350.0, 0.1, 0.1)  # setup_ip02_sip.m: Q = diag([35 350 0.1 0.1])
LQR_R = 0.02  # setup_ip02_sip.m: R = 0.02
ENGAGE_DEG = 10.0  # setup_ip02_sip.m: epsilon = 10 deg, the window in which the balance is engaged
FALL_DEG = 20.0  # setup_ip02_sip.m: ALPHA_MAX = 20 deg, beyond which the motor is stopped
X_MAX_M = 0.3  # setup_ip02_sip.m: X_MAX = 0.3 m, the cart's safety limit either side of mid-track


def sip_params(**overrides: float) -> GantryParams:
    """The SIP's parameters: the long pendulum on the cart without its extra weight (the courseware's
    ``PEND_TYPE = 'LONG_24IN'``, ``IP02_LOAD_TYPE = 'NO_LOAD'``: B_eq 4.3 N s/m), then overrides by name.

    Examples
    --------
    >>> p = sip_params()
    >>> p.M_w, p.B_eq, p.L_p
    (0.0, 4.3, 0.6413)
    """
    return GantryParams.preset("long", cart_weight=False, **overrides)


def sip_rig(rig: RigConfig | None = None) -> RigConfig:
    """The rig's facts for the SIP: the cart starts at mid-track (the courseware's encoder zero), so its travel
    window is the track less the stop margin each side: +/-0.357 m with the IP02's 0.814 m track.

    The courseware's own limit is X_MAX = 0.3 m. A pi/2 rad/s tap on the balanced pendulum needs 0.32 m of
    travel at +/-10 V with its LQR (the twin, measured in tests/core/test_sip.py), so this lab keeps the track's
    window rather than the courseware's tighter one.

    Examples
    --------
    >>> sip_rig().window_m
    (-0.357, 0.357)
    """
    base = rig if rig is not None else RigConfig()
    return dataclasses.replace(base, start_from_left_m=base.track_travel_m / 2.0)


def from_upright(alpha_rad: float) -> float:
    """The pendulum's angle from upright (rad, in [-pi, pi)) for report eq. (1)'s angle from hanging down.

    Examples
    --------
    >>> round(from_upright(math.pi + 0.1), 6), round(from_upright(math.pi - 0.1), 6), round(from_upright(0.0), 6)
    (0.1, -0.1, -3.141593)
    """
    e = alpha_rad - math.pi
    return e - 2.0 * math.pi * math.floor((e + math.pi) / (2.0 * math.pi))


def upright_matrices(params: GantryParams | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A (4x4) and B (4x1) of report eq. (1) linearised about upright, the angle from upright (default: the
    SIP's parameters, :func:`sip_params`).

    With ``alpha = pi + alpha_up``, ``sin(alpha) ~ -alpha_up`` and ``cos(alpha) ~ -1``: the gravity terms change
    sign (the pendulum's open-loop pole at about +4.8 rad/s is unstable), and so do the couplings through the
    pendulum's cosine. Tested against a finite-difference Jacobian of eq. (1) at upright.

    Examples
    --------
    >>> A, B = upright_matrices()
    >>> round(float(A[3, 1]), 2), round(float(B[3, 0]), 4)
    (27.82, 5.2472)
    """
    p = params if params is not None else sip_params()
    M, m, l, I = p.M_c, p.M_p, p.l_p, p.I_p
    den = (M + m) * I + M * m * l**2
    J = I + m * l**2
    b_total = p.B_eq + p.back_emf_damping
    a = p.force_per_volt
    A = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, m**2 * l**2 * p.g / den, -J * b_total / den, -m * l * p.B_p / den],
            [0.0, (M + m) * m * p.g * l / den, -m * l * b_total / den, -(M + m) * p.B_p / den],
        ]
    )
    B = np.array([[0.0], [0.0], [J * a / den], [m * l * a / den]])
    return A, B


def upright_model(params: GantryParams | None = None) -> LinearModel:
    """The SIP's linear model about upright (:func:`upright_matrices`) as a :class:`LinearModel`, for
    ``place_gains``, ``lqr_gains`` and ``closed_loop_poles``.

    Examples
    --------
    >>> ev = np.linalg.eigvals(upright_model().A)
    >>> bool(ev.real.max() > 4.0)  # unstable open loop: the pendulum falls
    True
    """
    p = params if params is not None else sip_params()
    A, B = upright_matrices(p)
    return LinearModel(A, B, p)


def balance_gains(params: GantryParams | None = None, Q: tuple[float, ...] = LQR_Q,
                  R: float = LQR_R) -> NDArray[np.float64]:
    """The courseware's LQR balance gains (``v = -K [x_c - x_ref, alpha_up, xdot_c, alphadot]``), V/m, V/rad,
    V.s/m, V.s/rad.

    Parameters
    ----------
    params : GantryParams, optional
    Q : 4 floats
        The diagonal of the state weight (default the courseware's).
    R : float
        The voltage weight.

    Examples
    --------
    >>> [round(float(k), 1) for k in balance_gains()]
    [-41.8, 182.7, -46.6, 26.0]
    """
    from .design import lqr_gains  # python-control, imported when a design is asked for

    return lqr_gains(upright_model(params), np.diag(Q), R)
