"""Offline runs of the twin: one design (:func:`simulate`), many (:func:`simulate_batch`),
and the stepping interface (:class:`Twin`) that the live session advances sample by sample."""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from ..metrics import settling_time_disturbance, settling_time_initial_final, settling_time_peak_error
from ..model import state_matrices
from ..params import GantryParams
from . import _kernel as kn
from ._batch import batch_metrics, run_lanes
from ._lanes import lanes_fit
from .config import Balance, ControllerSpec, IntegralTracker, RigConfig, Scenario, phys_vector

PEAK_ERROR_NOTE = ("the stepinfo rule (the MATLAB call in the report's appendix): a band of 5 % of the peak error "
                   "around y_final = 0.5 deg, so its lower edge sits near 0 deg and a small negative tail of alpha "
                   "counts as unsettled; alpha_settling_time_s (within 5 % of the peak) is the report's tau_s")
_BATCH_LOCK = threading.Lock()  # numba's default threading layer must not be entered twice at once


@dataclass(frozen=True)
class Event:
    """Something the safety layer or the track did: kind, time (s) and detail."""

    kind: str  # "voltage_saturation" | "x_limit" | "end_stop"
    t_s: float
    detail: str = ""


@dataclass(frozen=True)
class SimulationResult:
    """Time series at the sample rate (or the output rate), events and metrics of one run."""

    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    alpha_rad: NDArray[np.float64]
    x_meas_m: NDArray[np.float64]
    alpha_meas_rad: NDArray[np.float64]
    v_cmd_v: NDArray[np.float64]
    v_applied_v: NDArray[np.float64]
    events: list[Event]
    metrics: dict[str, float]
    reasons: dict[str, str] = field(default_factory=dict)


def _plant_args(params: GantryParams, rig: RigConfig, hold_cart: bool) -> tuple[NDArray[np.float64], ...]:
    A, B = state_matrices(params)
    rv = rig.rig_vector(params)
    rv[12] = float(hold_cart)
    return phys_vector(params), rv, rig.filter_vector(), A, B.reshape(-1)


def window_text(rig: RigConfig) -> str:
    lo, hi = rig.window_m
    return f"the travel window {lo:+.3f} to {hi:+.3f} m"


def _events(st: NDArray[np.float64], rig: RigConfig) -> list[Event]:
    ev: list[Event] = []
    if not math.isnan(st[3]):
        ev.append(Event("voltage_saturation", float(st[3]),
                        f"command beyond +/-{rig.v_max:g} V for {int(st[2])} samples"))
    if not math.isnan(st[4]):
        if st[7] == 3.0:
            ev.append(Event("bad_command", float(st[4]), f"the law asked for a non-finite or absurd voltage "
                                                         f"(beyond {rig.v_absurd:g} V): motor cut to 0 V"))
        elif st[7] == 4.0:
            ev.append(Event("fall", float(st[4]), "the pendulum fell beyond the balance's limit: motor cut to 0 V"))
        else:
            why = "left" if st[7] == 1.0 else "would be left by the coasting cart"
            ev.append(Event("x_limit", float(st[4]), f"{window_text(rig)} {why}: motor cut to 0 V"))
    if not math.isnan(st[5]):
        ev.append(Event("end_stop", float(st[5]), "right" if st[6] > 0 else "left"))
    return sorted(ev, key=lambda e: e.t_s)


def _metrics(t: NDArray[np.float64], x: NDArray[np.float64], alpha: NDArray[np.float64], v: NDArray[np.float64],
             st: NDArray[np.float64], controller: ControllerSpec, band: float) -> tuple[dict[str, float], dict[str, str]]:
    reasons: dict[str, str] = {}

    def put(name: str, metric: tuple[float, str | None]) -> float:
        if metric[1]:
            reasons[name] = metric[1]
        return float(metric[0])

    if isinstance(controller, Balance):  # the inverted pendulum's angle is measured from upright
        alpha = np.mod(alpha, 2.0 * np.pi) - np.pi
    alpha_deg = np.degrees(alpha)
    tail = t >= t[-1] - 2.0
    m = {
        "alpha_settling_time_s": put("alpha_settling_time_s", settling_time_disturbance(t, alpha, band)),
        # the stepinfo rule, as the report's appendix calls it: alpha in degrees, y_final 0.5 deg, 5 % of the peak error
        "alpha_settling_time_peak_error_s": put(
            "alpha_settling_time_peak_error_s", settling_time_peak_error(t, alpha_deg, 0.5, 0.05)
        ),
        "peak_alpha_rad": float(np.max(np.abs(alpha))),
        "peak_voltage_v": float(st[0]),
        "max_abs_x_m": float(st[1]),
        "x_min_m": float(np.min(x)),  # at the output rate
        "x_max_m": float(np.max(x)),
        "x_final_m": float(x[-1]),
        "voltage_std_last_2s_v": float(np.std(v[tail])),
        "saturated_samples": float(st[2]),
    }
    reasons.setdefault("alpha_settling_time_peak_error_s", PEAK_ERROR_NOTE)
    if isinstance(controller, IntegralTracker):
        target = controller.target_m
        span = target - float(x[0])  # the move, from where the run starts
        m["x_overshoot_pct"] = max(0.0, float(np.max((x - target) / span)) * 100.0) if abs(span) >= 1e-3 else math.nan
        if abs(span) < 1e-3:
            reasons["x_overshoot_pct"] = "the cart starts at target_m, so overshoot has no scale"
        m["x_settling_time_s"] = put("x_settling_time_s", settling_time_initial_final(t, x, target, 0.02))
    return m, reasons


def simulate(controller: ControllerSpec, scenario: Scenario | None = None, params: GantryParams | None = None,
             rig: RigConfig | None = None, output_rate_hz: float | None = None,
             settling_band: float = 0.05) -> SimulationResult:
    """One sampled-data run of the twin.

    Parameters
    ----------
    controller : ControllerSpec
        ZeroVoltage, ConstantVoltage, SineVoltage, Regulator or IntegralTracker.
    scenario : Scenario
        Duration, release angle, tap, held cart.
    params, rig : GantryParams, RigConfig
    output_rate_hz : float, optional
        Decimate the series to this rate (default: every sample).
    settling_band : float
        Band of ``alpha_settling_time_s`` (disturbance definition).

    Examples
    --------
    >>> from gantry_core.twin import Regulator, Scenario
    >>> r = simulate(Regulator([40.13, -63.95, 19.30, 2.16]), Scenario(5.0, tap_alpha_dot_rad_s=1.5708))
    >>> r.t_s.size, r.events
    (5000, [])
    """
    scenario, rig, n, every, k_tap, (phys, rv, fv, A, B) = _run_setup(scenario, params, rig, output_rate_hz)
    x = scenario.start_state()
    cs, st = np.zeros(kn.N_CS), _fresh_stats()
    if isinstance(controller, IntegralTracker):  # engaged where the cart starts, bumplessly
        cs[4] = controller.integral_start(float(x[0]))
    out = np.zeros(((n + every - 1) // every, kn.N_OUT))
    kn.advance(n, 0, x, cs, st, controller.vector(), phys, rv, fv, A, B, k_tap, scenario.tap_alpha_dot_rad_s,
               0, every, out)
    metrics, reasons = _metrics(out[:, 0], out[:, 1], out[:, 2], out[:, 6], st, controller, settling_band)
    cols = out.T.copy()
    return SimulationResult(t_s=cols[0], x_m=cols[1], alpha_rad=cols[2], x_meas_m=cols[3], alpha_meas_rad=cols[4],
                            v_cmd_v=cols[5], v_applied_v=cols[6], events=_events(st, rig),
                            metrics=metrics, reasons=reasons)


class _Run(NamedTuple):
    """A run's setup with the defaults filled in, shared by simulate and simulate_batch."""

    scenario: Scenario
    rig: RigConfig
    n: int  # samples
    every: int  # decimation of the recorded series
    k_tap: int  # sample of the tap, -1 for none
    plant: tuple[NDArray[np.float64], ...]  # the kernel's phys, rig, filter, A, B arrays


def _run_setup(scenario: Scenario | None, params: GantryParams | None, rig: RigConfig | None,
               output_rate_hz: float | None) -> _Run:
    scenario, params, rig = scenario or Scenario(), params or GantryParams(), rig or RigConfig()
    return _Run(scenario, rig, round(scenario.duration_s * rig.sample_rate_hz), _decimation(rig, output_rate_hz),
                round(scenario.tap_at_s * rig.sample_rate_hz) if scenario.tap_alpha_dot_rad_s else -1,
                _plant_args(params, rig, scenario.hold_cart))


def _decimation(rig: RigConfig, output_rate_hz: float | None) -> int:
    if output_rate_hz is None:
        return 1
    if not (math.isfinite(output_rate_hz) and 0 < output_rate_hz <= rig.sample_rate_hz):
        raise ParameterError(
            f"output_rate_hz must be > 0 and at most the sample rate {rig.sample_rate_hz:g} Hz, got {output_rate_hz}"
        )
    return max(1, round(rig.sample_rate_hz / output_rate_hz))


def _fresh_stats() -> NDArray[np.float64]:
    st = np.zeros(kn.N_ST)
    st[3:6] = np.nan
    return st


@dataclass(frozen=True)
class DesignResult:
    """Metrics and events of one design in a batch; feasible = no saturation, trip or end stop."""

    metrics: dict[str, float]
    events: list[Event]
    feasible: bool
    reasons: dict[str, str] = field(default_factory=dict)


def simulate_batch(controllers: Sequence[ControllerSpec], scenario: Scenario | None = None,
                   params: GantryParams | None = None, rig: RigConfig | None = None,
                   output_rate_hz: float = 200.0, settling_band: float = 0.05,
                   chunk: int = 512) -> list[DesignResult]:
    """Many designs on the same scenario, simulated together (across SIMD lanes and cores where they fit).

    Series are kept only at ``output_rate_hz`` and in chunks of ``chunk``
    designs, so memory stays bounded for 10,000 designs.

    Examples
    --------
    >>> from gantry_core.twin import Regulator, Scenario
    >>> res = simulate_batch([Regulator([40.13, -63.95, 19.30, 2.16])] * 2, Scenario(2.0, tap_alpha_dot_rad_s=1.57))
    >>> [r.feasible for r in res]
    [True, True]
    """
    scenario, rig, n, every, k_tap, (phys, rv, fv, A, B) = _run_setup(scenario, params, rig, output_rate_hz)
    results: list[DesignResult] = []
    for lo in range(0, len(controllers), chunk):
        part = controllers[lo : lo + chunk]
        N = len(part)
        X = np.tile(scenario.start_state(), (N, 1))
        CS, ST = np.zeros((N, kn.N_CS)), np.tile(_fresh_stats(), (N, 1))
        for d, c in enumerate(part):
            if isinstance(c, IntegralTracker):
                CS[d, 4] = c.integral_start(float(X[d, 0]))
        CTRL = np.stack([c.vector() for c in part])
        OUT = np.zeros((N, (n + every - 1) // every, kn.N_OUT))
        done: list[DesignResult | None] = [None] * N
        finish = partial(_finish, done, OUT, ST, part, rig, settling_band)
        if lanes_fit(CTRL, rv):  # the designs across SIMD lanes, on every core (most maps and batches)
            run_lanes(n, X, CS, ST, CTRL, (phys, rv, fv), k_tap, scenario.tap_alpha_dot_rad_s, every, OUT, finish)
        else:
            with _BATCH_LOCK:
                kn.advance_batch(n, X, CS, ST, CTRL, phys, rv, fv, A, B, k_tap, scenario.tap_alpha_dot_rad_s, every,
                                 OUT)
            finish(0, N)
        results.extend(r for r in done if r is not None)  # (every row is done: a failure raised above)
    return results


def _finish(done: list[DesignResult | None], OUT: NDArray[np.float64], ST: NDArray[np.float64],
            part: Sequence[ControllerSpec], rig: RigConfig, band: float, a: int, b: int) -> None:
    """The results of rows a:b of a batch, once run (by the thread that ran them, see ``_batch.run_lanes``)."""
    fast = batch_metrics(OUT[a:b], ST[a:b], part[a:b], band)
    for d in range(a, b):
        got = fast[d - a]
        if got is not None:
            metrics, reasons = got
            reasons.setdefault("alpha_settling_time_peak_error_s", PEAK_ERROR_NOTE)
        else:
            o = OUT[d]
            metrics, reasons = _metrics(o[:, 0], o[:, 1], o[:, 2], o[:, 6], ST[d], part[d], band)
        events = _events(ST[d], rig)
        done[d] = DesignResult(metrics, events, not events, reasons)
