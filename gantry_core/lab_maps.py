"""Design maps and auto-tune for the other labs: the crane's shaper kind by the cart loop's speed, and the inverted
pendulum's LQR weights (Q on alpha by R). The course's pole-placement explorer is :mod:`gantry_core.explore`.

Each cell is one design run on the twin with the lab's own test (a 0.5 m move; a pi/2 rad/s tap on the balanced
pendulum); a design is feasible when the twin trips nothing and it keeps to the lab's limits. Auto-tune is the
map's best feasible cell: the fastest move that leaves at most ``sway_limit_deg`` of sway, the balance that
settles the tap soonest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import GantryError
from .model import LinearModel
from .params import GantryParams
from .shaping import design_shaper
from .twin import Balance, RigConfig, Scenario, simulate_batch
from .twin.moves import CART_GAINS, crane_mode, simulate_move

TRIPS = ("fall", "x_limit", "end_stop", "bad_command", "stall")
BALANCE_TAP_AT_S = 1.0  # the tap comes a second after the balance engages upright, at rest


@dataclass(frozen=True)
class Cell:
    """One design of a map: its inputs, what the twin measured, why it is not feasible ('' if it is)."""

    inputs: dict[str, float | str]
    metrics: dict[str, float]
    broken: str = ""
    K: list[float] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return not self.broken


def cart_gains_at(kp: float) -> tuple[float, float]:
    """The cart loop (kp, kd) at proportional gain kp, its damping kept as the lab's (30, 8): kd scales with the
    square root of kp, as the loop's natural frequency does.

    Examples
    --------
    >>> cart_gains_at(30.0), [round(g, 3) for g in cart_gains_at(120.0)]
    ((30.0, 8.0), [120.0, 16.0])
    """
    kp0, kd0 = CART_GAINS
    return float(kp), float(kd0 * math.sqrt(kp / kp0))


def crane_map(shapers: Sequence[str], kps: Sequence[float], distance_m: float = 0.5,
              params: GantryParams | None = None, rig: RigConfig | None = None, sway_limit_deg: float = 1.0,
              v_margin: float = 0.9) -> list[Cell]:
    """Each shaper kind ("none" for a step) at each cart loop's kp: the move's residual sway, time and voltage.

    Examples
    --------
    >>> cells = crane_map(["none", "zv"], [30.0])
    >>> [(c.inputs["shaper"], round(c.metrics["residual_sway_deg"], 1), c.feasible) for c in cells]
    [('none', 20.9, False), ('zv', 0.2, True)]
    """
    p = params if params is not None else GantryParams()
    r = rig if rig is not None else RigConfig()
    model = LinearModel.from_params(p)
    cells = []
    for kp in kps:
        gains = cart_gains_at(kp)
        omega, zeta = crane_mode(model, gains)
        for kind in shapers:
            shaper = None if kind == "none" else design_shaper(kind, omega, zeta)
            m = simulate_move(distance_m, shaper, gains, p, r)
            metrics = {"residual_sway_deg": math.degrees(m.residual_sway_rad), "move_time_s": m.move_time_s,
                       "peak_voltage_v": m.peak_voltage_v}
            trips = [e.kind for e in m.events if e.kind in TRIPS]
            broken = (f"the twin trips: {trips[0].replace('_', ' ')}" if trips else
                      f"peak |V| {m.peak_voltage_v:.2f} V beyond {v_margin:g} x {r.v_max:g} V"
                      if m.peak_voltage_v > v_margin * r.v_max else
                      f"sway {metrics['residual_sway_deg']:.2f} deg beyond {sway_limit_deg:g} deg"
                      if metrics["residual_sway_deg"] > sway_limit_deg else
                      "the cart never settles at its target" if not math.isfinite(m.move_time_s) else "")
            cells.append(Cell({"shaper": kind, "kp": gains[0], "kd": gains[1]}, metrics, broken, list(gains)))
    return cells


def balance_map(q_alphas: Sequence[float], rs: Sequence[float], params: GantryParams | None = None,
                rig: RigConfig | None = None, q: Sequence[float] = (35.0, 350.0, 0.1, 0.1),
                tap_rad_s: float = math.pi / 2, duration_s: float = 8.0, alpha_margin: float = 0.75,
                travel_margin_m: float = 0.02, chatter_v: float = 0.5) -> list[Cell]:
    """The balance's LQR at each weight on alpha (Q's second entry, the others ``q``'s) and each R: a tap on the
    balanced pendulum on the twin, its settling (after the tap), peak angle, travel and chatter. Feasible: no trip,
    the peak within ``alpha_margin`` of the fall's 20 deg, the cart ``travel_margin_m`` inside the window, the
    voltage at rest under ``chatter_v`` rms (a design at the edge of any of these on the twin is one a real rig
    would cross).

    Examples
    --------
    >>> from gantry_core.sip import sip_params, sip_rig
    >>> cells = balance_map([350.0], [0.02], sip_params(), sip_rig())
    >>> round(cells[0].metrics["peak_alpha_deg"], 1), cells[0].feasible
    (10.9, True)
    """
    from .sip import FALL_DEG, balance_gains, sip_params, sip_rig

    p = params if params is not None else sip_params()
    r = rig if rig is not None else sip_rig()
    designs: list[tuple[dict[str, float | str], list[float] | str]] = []
    for qa in q_alphas:
        for R in rs:
            try:
                K = [float(k) for k in balance_gains(p, (q[0], float(qa), q[2], q[3]), float(R))]
                designs.append(({"q_alpha": float(qa), "R": float(R)}, K))
            except GantryError as exc:
                designs.append(({"q_alpha": float(qa), "R": float(R)}, str(exc)))
    runnable = [K for _, K in designs if not isinstance(K, str)]
    scen = Scenario(duration_s, initial_state=(0.0, math.pi, 0.0, 0.0), tap_alpha_dot_rad_s=tap_rad_s,
                    tap_at_s=BALANCE_TAP_AT_S)
    results = iter(simulate_batch([Balance(tuple(K)) for K in runnable], scen, p, r))
    cells = []
    for inputs, gains in designs:
        if isinstance(gains, str):
            cells.append(Cell(inputs, {}, gains))
            continue
        K, res = gains, next(results)
        m = res.metrics
        metrics = {"alpha_settling_time_s": m["alpha_settling_time_s"] - BALANCE_TAP_AT_S,
                   "peak_alpha_deg": math.degrees(m["peak_alpha_rad"]), "max_travel_m": m["max_abs_x_m"],
                   "peak_voltage_v": m["peak_voltage_v"], "chatter_v": m["voltage_std_last_2s_v"],
                   "saturated_s": m["saturated_samples"] / r.sample_rate_hz}
        trips = [e for e in res.events if e.kind in TRIPS]
        room = min(-r.window_m[0], r.window_m[1]) - travel_margin_m
        broken = (f"the twin trips: {trips[0].kind.replace('_', ' ')} at {trips[0].t_s:.2f} s" if trips else
                  f"peak {metrics['peak_alpha_deg']:.1f} deg from upright, beyond {alpha_margin:g} of the fall's "
                  f"{FALL_DEG:g} deg" if metrics["peak_alpha_deg"] > alpha_margin * FALL_DEG else
                  f"the cart travels {metrics['max_travel_m']:.3f} m, within {travel_margin_m:g} m of the window's "
                  "edge" if metrics["max_travel_m"] > room else
                  f"the voltage chatters at rest ({metrics['chatter_v']:.2f} V rms)" if metrics["chatter_v"] > chatter_v
                  else "it does not settle within the run" if not math.isfinite(metrics["alpha_settling_time_s"])
                  else "")
        cells.append(Cell(inputs, metrics, broken, K))
    return cells


def best(cells: Sequence[Cell], metric: str) -> Cell | None:
    """The feasible cell with the least ``metric`` (auto-tune's answer), None if none is feasible.

    Examples
    --------
    >>> best([Cell({"a": 1}, {"t": 2.0}), Cell({"a": 2}, {"t": 1.0}), Cell({"a": 3}, {"t": 0.5}, "trips")], "t").inputs
    {'a': 2}
    """
    ok = [c for c in cells if c.feasible and np.isfinite(c.metrics.get(metric, math.nan))]
    return min(ok, key=lambda c: c.metrics[metric]) if ok else None
