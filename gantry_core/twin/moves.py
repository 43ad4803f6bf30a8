"""The crane's move on the twin: the cart to a target under a position loop, its reference shaped or not.

The cart loop is state feedback on the cart alone, ``v = -(kp (x - x_ref) + kd xdot)`` (a
:class:`Regulator` with no pendulum gains), so the payload swings freely and only the reference
can keep it still. A shaped move steps the reference at the shaper's impulses, to the sample.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from ..model import LinearModel
from ..params import GantryParams
from ..shaping import Shaper
from .config import Regulator, RigConfig
from .simulate import Event
from .stepper import Twin

CART_GAINS = (30.0, 8.0)  # kp V/m, kd V s/m: a 0.25 m step asks 7.5 V, inside the amplifier's 10 V
SETTLE_S, OBSERVE_S = 2.0, 4.0  # the cart loop settles (its slowest pole ~ -2 /s) before the sway is read
ARRIVED_M = 0.005  # the cart has arrived within 5 mm (1 % of the lab's 0.5 m)


def cart_law(cart_gains: Sequence[float], x_ref_m: float) -> Regulator:
    """The cart loop as the rig's regulator: gains on x and xdot only."""
    kp, kd = (float(g) for g in cart_gains)
    if not (math.isfinite(kp) and math.isfinite(kd) and kp > 0 and kd >= 0):
        raise ParameterError(f"cart_gains must be kp > 0 V/m and kd >= 0 V s/m, got {list(cart_gains)}")
    return Regulator((kp, 0.0, kd, 0.0), x_ref_m)


def crane_mode(model: LinearModel, cart_gains: Sequence[float] = CART_GAINS) -> tuple[float, float]:
    """The swing's natural frequency (rad/s) and damping ratio under the cart loop: the lightly damped pair of
    ``A - B K`` (close to the pendulum's own, since a stiff loop nearly holds the cart).

    >>> w, z = crane_mode(LinearModel.from_params())
    >>> round(w, 3), round(z, 4)
    (4.738, 0.0226)
    """
    K = np.array(cart_law(cart_gains, 0.0).K)
    poles = np.linalg.eigvals(model.A - model.B @ K[None, :])
    pair = [p for p in poles if p.imag > 1e-9]
    if not pair:
        raise ParameterError("the cart loop leaves no swinging mode to shape (no complex pole pair)")
    p = min(pair, key=lambda q: -q.real / abs(q))  # the least damped pair
    return float(abs(p)), float(-p.real / abs(p))


@dataclass(frozen=True)
class MoveResult:
    """One move: its series (every sample), the reference's steps, and what a crane engineer reads off it."""

    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    alpha_rad: NDArray[np.float64]
    x_meas_m: NDArray[np.float64]  # as the encoders read them (quantised): what a rig's run is measured from
    alpha_meas_rad: NDArray[np.float64]
    v_applied_v: NDArray[np.float64]
    reference: list[tuple[float, float]]  # (t s, x_ref m) at each step
    residual_sway_rad: float  # peak |alpha| from SETTLE_S after the last step, for OBSERVE_S
    move_time_s: float  # until the cart stays within ARRIVED_M of its target
    peak_voltage_v: float
    events: list[Event]


def move_steps(distance_m: float, shaper: Shaper | None) -> list[tuple[float, float]]:
    """The reference's steps of a move: (s after the start, m from where the cart starts); one for a step."""
    if not (math.isfinite(distance_m) and distance_m != 0):
        raise ParameterError(f"distance_m must be a finite, non-zero move, got {distance_m}")
    return shaper.reference(distance_m) if shaper else [(0.0, distance_m)]


def simulate_move(distance_m: float = 0.5, shaper: Shaper | None = None,
                  cart_gains: Sequence[float] = CART_GAINS, params: GantryParams | None = None,
                  rig: RigConfig | None = None, start: Sequence[float] | None = None) -> MoveResult:
    """The cart moved ``distance_m`` under the cart loop, its reference stepped at once or shaped.

    Parameters
    ----------
    distance_m : float
        The move, m (the lab's 0.5 m), from where the cart starts.
    shaper : Shaper, optional
        From :mod:`gantry_core.shaping`; None for an unshaped step.
    cart_gains : (kp V/m, kd V s/m)
    params, rig : GantryParams, RigConfig
    start : (x_c, alpha, xdot_c, alphadot), optional
        The state the move starts from (a live rig's); at rest at the start position by default.
        Times and the reference are then from this start, as the series' are.

    Examples
    --------
    >>> from gantry_core.shaping import zv
    >>> step, shaped = simulate_move(0.5), simulate_move(0.5, zv(*crane_mode(LinearModel.from_params())))
    >>> round(math.degrees(step.residual_sway_rad)), shaped.residual_sway_rad < step.residual_sway_rad / 10
    (21, True)
    """
    return simulate_steps(move_steps(distance_m, shaper), cart_gains, params, rig, start)


def simulate_steps(steps: Sequence[tuple[float, float]], cart_gains: Sequence[float] = CART_GAINS,
                   params: GantryParams | None = None, rig: RigConfig | None = None,
                   start: Sequence[float] | None = None) -> MoveResult:
    """:func:`simulate_move` from the reference's steps themselves (s after the start, m from where the cart
    starts), the first at 0: what a rig is sent, and vets.

    >>> r = simulate_steps([(0.0, 0.2), (0.66, 0.4)], start=(0.1, 0.0, 0.0, 0.0))
    >>> r.reference, round(float(r.x_m[-1]), 3), r.events
    ([(0.0, 0.30000000000000004), (0.66, 0.5)], 0.5, [])
    """
    rig = rig or RigConfig()
    x0 = np.zeros(4) if start is None else np.asarray(start, dtype=float)
    if x0.shape != (4,) or not np.all(np.isfinite(x0)):
        raise ParameterError(f"start must be 4 finite numbers (x_c, alpha, xdot_c, alphadot), got {start}")
    times = [float(t) for t, _ in steps]
    if not steps or times[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(times)):
        raise ParameterError(f"steps must start at 0 s and go on in increasing time, got {list(steps)}")
    reference = [(t, float(x0[0]) + d) for t, d in steps]
    twin = Twin(cart_law(cart_gains, float(x0[0])), params, rig)
    twin.plant.x[:] = x0
    dt = 1.0 / rig.sample_rate_hz
    t_end = reference[-1][0] + SETTLE_S + OBSERVE_S
    rows, k = [], 0
    for t_s, x_ref in reference:
        at = round(t_s / dt)
        if at > k:
            rows.append(twin.step(at - k))
            k = at
        twin.set_controller(cart_law(cart_gains, x_ref))
    rows.append(twin.step(round(t_end / dt) - k))
    out = np.vstack(rows)
    t, x, alpha, va = out[:, 0], out[:, 1], out[:, 2], out[:, 6]
    residual, move_time = move_metrics(t, x, alpha, reference)
    return MoveResult(t_s=t, x_m=x, alpha_rad=alpha, x_meas_m=out[:, 3], alpha_meas_rad=out[:, 4], v_applied_v=va,
                      reference=reference,
                      residual_sway_rad=residual, move_time_s=move_time,
                      peak_voltage_v=float(np.max(np.abs(va))), events=twin.events())


def move_metrics(t: NDArray[np.float64], x: NDArray[np.float64], alpha: NDArray[np.float64],
                 reference: Sequence[tuple[float, float]]) -> tuple[float, float]:
    """(residual sway rad, move time s) of a move's series, from its start (t = 0 at the first step): the
    peak |alpha| from SETTLE_S after the last step for OBSERVE_S, and when the cart last was over ARRIVED_M
    from its target (NaN if it never arrived). The same for a live rig's window and for the twin's."""
    last, target = reference[-1]
    after = (t >= last + SETTLE_S) & (t <= last + SETTLE_S + OBSERVE_S)
    if not after.any():
        raise ParameterError(f"the series ends before the sway is read ({last + SETTLE_S:.2f} s)")
    away = np.flatnonzero(np.abs(x - target) > ARRIVED_M)
    arrived = away[-1] + 1 if away.size else 0  # the first sample of the cart's last stay near its target
    move_time = float(t[arrived]) - float(t[0]) if arrived < t.size else math.nan
    return float(np.max(np.abs(alpha[after]))), move_time
