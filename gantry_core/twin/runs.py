"""What a run measures, and the twin's prediction of it from the run's own start state.

The same function measures a recorded window and the twin's predicted one, so
the two figures beside each other in a run's result are computed alike. Time
``t`` is measured from the stimulus (the sample a tap, a sine or a move took
effect at). Every function is pure: arrays in, numbers out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis import coupled_mode, frequency_response
from ..errors import AnalysisError
from ..experiment import sine_response
from ..metrics import (
    Metric,
    settling_time_disturbance,
    settling_time_initial_final,
    settling_time_peak_error,
)
from ..model import LinearModel
from ..params import GantryParams
from .config import Balance, IntegralTracker, Regulator, RigConfig, Scenario, SineVoltage, ZeroVoltage
from .simulate import SimulationResult, simulate

State = Sequence[float]
LINEAR_TOLERANCE = 0.05  # a sine test is "linear" while the twin's nonlinear |G| is within 5 % of the model's


def _state(x0: State) -> tuple[float, float, float, float]:
    a, b, c, d = (float(v) for v in x0)
    return (a, b, c, d)


def _put(out: dict[str, float], reasons: dict[str, str], name: str, m: Metric) -> None:
    out[name] = float(m.value)
    if m.reason:
        reasons[name] = m.reason


# Each settling time by its rule; the report's own tau_s is the 5 %-of-peak one (its "settling time" of alpha after
# a tap or a move, the figure Tables 5-8 compare). The stepinfo rule is the MATLAB call of the report's appendix,
# whose band sits near 0 deg on a sampled, quantised alpha (see the reasons it gives).
SETTLING_TIMES: dict[str, str] = {
    "alpha_settling_time_s": "α settling time τ_s, the report's: |α| within 5 % of its peak from then on",
    "alpha_settling_time_peak_error_s": "α settling time, stepinfo rule: within 5 % of the peak error about "
                                        "y_final = 0.5° (the MATLAB call in the report's appendix)",
    "alpha_settling_time_initial_final_s": "α settling time, initial-to-final rule: within 2 % of |y_final − y(0)|",
    "x_settling_time_s": "x_c settling time: within 2 % of the move",
}


def paired(measured: dict[str, float], predicted: dict[str, float], why_m: dict[str, str],
           why_p: dict[str, str]) -> dict[str, Any]:
    """{name: {"measured", "predicted"}} of a run's metrics, and the reasons for any NaN, named.

    Examples
    --------
    >>> paired({"a": 1.0}, {"a": 2.0}, {}, {"a": "never settles"})
    {'a': {'measured': 1.0, 'predicted': 2.0}, 'reasons': {'a (predicted)': 'never settles'}}
    """
    out: dict[str, Any] = {k: {"measured": measured[k], "predicted": predicted.get(k)} for k in measured}
    reasons = {f"{k} (measured)": v for k, v in why_m.items()} | {f"{k} (predicted)": v for k, v in why_p.items()}
    if reasons:
        out["reasons"] = reasons
    return out


def definitions(metrics: dict[str, float]) -> dict[str, str]:
    """The rule of each settling time among ``metrics`` (the report's tau_s said so).

    >>> definitions({"alpha_settling_time_s": 1.9, "peak_voltage_v": 3.7})
    {'alpha_settling_time_s': "α settling time τ_s, the report's: |α| within 5 % of its peak from then on"}
    """
    return {k: v for k, v in SETTLING_TIMES.items() if k in metrics}


def tap_metrics(t: ArrayLike, x: ArrayLike, alpha: ArrayLike, v: ArrayLike) -> tuple[dict[str, float], dict[str, str]]:
    """Part (iii): peak abs(alpha), alpha's settling time by the three rules (SETTLING_TIMES), peak voltage, travel.

    Examples
    --------
    >>> t = np.linspace(0, 5, 5001)
    >>> m, _ = tap_metrics(t, 0 * t, 0.2 * np.exp(-t) * np.sin(5 * t), 0 * t)
    >>> round(m["peak_alpha_deg"], 2), round(m["alpha_settling_time_s"], 2)
    (8.54, 2.98)
    """
    ta, xa, aa, va = (np.asarray(a, dtype=float) for a in (t, x, alpha, v))
    m: dict[str, float] = {"peak_alpha_deg": math.degrees(float(np.max(np.abs(aa))))}
    why: dict[str, str] = {}
    _put(m, why, "alpha_settling_time_s", settling_time_disturbance(ta, aa, 0.05))
    # the stepinfo rule, as the report's appendix calls it: alpha in degrees, y_final 0.5 deg, 5 % of the peak error
    _put(m, why, "alpha_settling_time_peak_error_s", settling_time_peak_error(ta, np.degrees(aa), 0.5, 0.05))
    _put(m, why, "alpha_settling_time_initial_final_s", settling_time_initial_final(ta, aa, 0.0, 0.02))
    m["peak_voltage_v"] = float(np.max(np.abs(va)))
    m["max_abs_x_m"] = float(np.max(np.abs(xa)))
    m["max_travel_m"] = float(np.max(np.abs(xa - xa[0])))
    return m, why


def step_metrics(t: ArrayLike, x: ArrayLike, alpha: ArrayLike, v: ArrayLike,
                 target_m: float) -> tuple[dict[str, float], dict[str, str]]:
    """Part (iv): overshoot of x_c, its 2 % settling time, final x_c, alpha's settling time, peak voltage."""
    ta, xa, aa, va = (np.asarray(a, dtype=float) for a in (t, x, alpha, v))
    m: dict[str, float] = {}
    why: dict[str, str] = {}
    span = target_m - float(xa[0])
    if abs(span) < 1e-3:
        m["x_overshoot_pct"] = math.nan
        why["x_overshoot_pct"] = "the cart started at the target, so overshoot has no scale"
    else:
        m["x_overshoot_pct"] = max(0.0, float(np.max((xa - target_m) / span)) * 100.0)
    _put(m, why, "x_settling_time_s", settling_time_initial_final(ta, xa, target_m, 0.02))
    m["x_final_m"] = float(xa[-1])
    _put(m, why, "alpha_settling_time_s", settling_time_disturbance(ta, aa, 0.05))
    m["peak_alpha_deg"] = math.degrees(float(np.max(np.abs(aa))))
    m["peak_voltage_v"] = float(np.max(np.abs(va)))
    return m, why


def model_point(model: LinearModel, omega_rad_s: float) -> tuple[float, float]:
    """The model's abs(G) (rad/V) and phase (deg) at omega, the phase unwrapped from 0.01 rad/s up as the Bode plot is."""
    fr = frequency_response(model, np.geomspace(min(0.01, omega_rad_s), omega_rad_s, 400))
    return float(fr.magnitude[-1]), float(fr.phase_deg[-1])


def phase_like(phase_deg: float, reference_deg: float) -> float:
    """phase_deg moved by whole turns to the branch nearest reference_deg (the model's unwrapping)."""
    return phase_deg + 360.0 * round((reference_deg - phase_deg) / 360.0)


def sine_measure(t: ArrayLike, alpha: ArrayLike, omega_rad_s: float, amplitude_v: float,
                 settle_s: float) -> dict[str, float]:
    """abs(G), phase and alpha's amplitude from the window after ``settle_s`` (whole periods, least squares)."""
    fit = sine_response(t, alpha, omega_rad_s, amplitude_v=amplitude_v, steady_after_s=settle_s)
    return {"gain_rad_per_v": fit.gain, "gain_db": fit.gain_db, "phase_deg": fit.phase_deg,
            "alpha_amplitude_deg": math.degrees(fit.amplitude), "window_start_s": fit.window_s[0],
            "window_end_s": fit.window_s[1], "residual_rms_deg": math.degrees(fit.residual_rms)}


def sine_length_s(omega_rad_s: float, settle_s: float, cycles: int) -> float:
    return settle_s + cycles * 2.0 * math.pi / omega_rad_s


def auto_settle_s(model: LinearModel) -> float:
    """How long the coupled mode's start-up transient takes to fall to 2 % (4 / (zeta omega_n)), s."""
    wn, zeta = coupled_mode(model)
    return 4.0 / (zeta * wn)


def predict_sine(amplitude_v: float, omega_rad_s: float, settle_s: float, cycles: int, x0: State,
                 params: GantryParams, rig: RigConfig) -> SimulationResult:
    """The twin (nonlinear, as the rig) driven by the sine from x0, a sample past the measured window."""
    n = sine_length_s(omega_rad_s, settle_s, cycles) + 2.0 / rig.sample_rate_hz
    return simulate(SineVoltage(amplitude_v, omega_rad_s, 0.0), Scenario(n, initial_state=_state(x0)), params, rig)


def twin_gain(amplitude_v: float, omega_rad_s: float, settle_s: float, cycles: int, x0: State,
              params: GantryParams, rig: RigConfig) -> dict[str, float]:
    r = predict_sine(amplitude_v, omega_rad_s, settle_s, cycles, x0, params, rig)
    return sine_measure(r.t_s, r.alpha_meas_rad, omega_rad_s, amplitude_v, settle_s)


def log_points(lo: float, hi: float, n: int, through: float) -> list[float]:
    """n frequencies from lo to hi, log-spaced, with ``through`` (omega_n) among them when it lies inside and
    n >= 3: each side of it log-spaced, its share of the n - 1 steps that of its width in log(omega).

    >>> [round(w, 3) for w in log_points(2, 10, 9, 4.8065)]
    [2.0, 2.49, 3.1, 3.86, 4.806, 5.773, 6.933, 8.326, 10.0]
    """
    if not (lo < through < hi and n >= 3):
        return [lo * (hi / lo) ** (i / (n - 1)) for i in range(n)]
    below = min(n - 2, max(1, round((n - 1) * math.log(through / lo) / math.log(hi / lo))))
    above = n - 1 - below
    return ([lo * (through / lo) ** (i / below) for i in range(below)]
            + [through * (hi / through) ** (i / above) for i in range(above + 1)])


def largest_sine_amplitude(omegas_rad_s: Sequence[float], settle_s: float, cycles: int, x0: State,
                           params: GantryParams, rig: RigConfig, v_high: float | None = None,
                           margin: float = 0.9) -> tuple[float, float]:
    """The largest amplitude (V) whose sine test at every omega keeps the cart inside the travel window on the
    twin from x0 (as the rig vets each sine: for the test's length and a second more), times ``margin`` (the
    run's own start is a few mm from x0), rounded down to 0.05 V; and the omega that limits it.

    The slowest omega first (it swings the cart furthest): bisection there, then each other omega only checks
    the amplitude found so far and bisects below it if it does not fit (about 20 runs of the twin in all).

    Examples
    --------
    >>> v, w = largest_sine_amplitude([3.0, 7.0], 4.0, 2, (0.275, 0.0, 0.0, 0.0), GantryParams(), RigConfig())
    >>> v, w
    (3.2, 3.0)
    """
    v_high = float(rig.v_max if v_high is None else v_high)

    def fits(v: float, w: float) -> bool:
        r = simulate(SineVoltage(v, w, 0.0), Scenario(sine_length_s(w, settle_s, cycles) + 1.0,
                                                       initial_state=_state(x0)), params, rig, output_rate_hz=50.0)
        return not any(e.kind in ("x_limit", "end_stop") for e in r.events)

    best, limiting = v_high, float(min(omegas_rad_s))
    for w in sorted(float(w) for w in omegas_rad_s):
        if fits(best, w):
            continue
        lo, hi = 0.0, best
        for _ in range(10):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if fits(mid, w) else (lo, mid)
        best, limiting = lo, w
    return math.floor(20.0 * margin * best + 1e-9) / 20.0, limiting


def linear_range(omega_rad_s: float, settle_s: float, cycles: int, params: GantryParams, rig: RigConfig,
                 v_high: float, tolerance: float = LINEAR_TOLERANCE) -> tuple[float, float]:
    """The largest amplitude (V) at omega whose twin response stays within ``tolerance`` of the linear
    model's abs(G), by bisection on the twin from rest, and the alpha amplitude (deg) it gives."""
    model = LinearModel.from_params(params)
    g_lin = model_point(model, omega_rad_s)[0]
    x0 = (0.0, 0.0, 0.0, 0.0)

    def off(v: float) -> tuple[bool, float]:
        g = twin_gain(v, omega_rad_s, settle_s, cycles, x0, params, rig)
        return abs(g["gain_rad_per_v"] - g_lin) > tolerance * g_lin, g["alpha_amplitude_deg"]

    lo, hi = 0.0, v_high
    alpha_lo = 0.0
    for _ in range(10):
        mid = 0.5 * (lo + hi)
        bad, amp = off(mid)
        if bad:
            hi = mid
        else:
            lo, alpha_lo = mid, amp
    return lo, alpha_lo


def predict_tap(K: Sequence[float], x_ref_m: float, x0: State, duration_s: float, params: GantryParams,
                rig: RigConfig) -> SimulationResult:
    """The regulator from the state just after the tap (the tap is in x0's alphadot)."""
    return simulate(Regulator(tuple(K), x_ref_m), Scenario(duration_s, initial_state=_state(x0)), params, rig)


def predict_balance_tap(K: Sequence[float], x_ref_m: float | None, x0: State, duration_s: float,
                        params: GantryParams, rig: RigConfig) -> SimulationResult:
    """The inverted pendulum's balance (gantry_core.sip) from the state just after the tap, holding the cart at
    x_ref_m (where the live law engaged; None: where the prediction starts)."""
    return simulate(Balance(tuple(K), x_ref_m=x_ref_m), Scenario(duration_s, initial_state=_state(x0)), params, rig)


def from_upright(alpha: ArrayLike) -> NDArray[np.float64]:
    """Angles from upright (rad, in [-pi, pi)) for eq. (1)'s angles from hanging down, element-wise.

    Examples
    --------
    >>> [round(float(a), 3) for a in from_upright([math.pi + 0.1, math.pi - 0.1])]
    [0.1, -0.1]
    """
    return np.asarray(np.mod(np.asarray(alpha, dtype=float), 2.0 * np.pi) - np.pi, dtype=float)


def predict_step(K: Sequence[float], target_m: float, x0: State, duration_s: float, params: GantryParams,
                 rig: RigConfig) -> SimulationResult:
    return simulate(IntegralTracker(tuple(K), target_m), Scenario(duration_s, initial_state=_state(x0)), params, rig)


def predict_free_swing(x0: State, duration_s: float, params: GantryParams, rig: RigConfig) -> SimulationResult:
    return simulate(ZeroVoltage(), Scenario(duration_s, initial_state=_state(x0), hold_cart=True), params, rig)


def series(r: SimulationResult, every: int = 10) -> dict[str, list[float]]:
    """A prediction's measured-like series (quantised as the encoders are), every ``every`` samples, for plots."""
    return {"t_s": r.t_s[::every].tolist(), "x_m": r.x_meas_m[::every].tolist(),
            "alpha_rad": r.alpha_meas_rad[::every].tolist(), "voltage_v": r.v_applied_v[::every].tolist()}


def cut_window(rows: ArrayLike, t0_s: float, length_s: float, rate_hz: float) -> NDArray[np.float64]:
    """The rows (t_s, ...) of the window that starts at the stimulus t0_s and lasts length_s, time from t0_s.

    Samples lie on the rate's grid; the window holds those with t0 <= t < t0 + length (half a
    sample's tolerance), so the server, the report and a notebook cut the same samples.
    """
    r = np.asarray(rows, dtype=float)
    keep = (r[:, 0] >= t0_s - 1e-6) & (r[:, 0] <= t0_s + length_s - 0.5 / rate_hz + 1e-6)
    w = r[keep].copy()
    w[:, 0] -= t0_s
    return w


def window_series(w: ArrayLike, every: int = 10) -> dict[str, list[float]]:
    """A measured window's rows (t from the stimulus, x_m, alpha_rad, v) every ``every`` samples, for plots."""
    a = np.asarray(w, dtype=float)[::every]
    return {"t_s": a[:, 0].tolist(), "x_m": a[:, 1].tolist(), "alpha_rad": a[:, 2].tolist(), "voltage_v": a[:, 3].tolist()}


def check_window(t: NDArray[np.float64], duration_s: float, rate_hz: float) -> None:
    """The window must hold every sample: a gap would make a measurement silently wrong."""
    expected = round(duration_s * rate_hz)
    if t.size < expected - 1:
        raise AnalysisError(f"the window holds {t.size} of its {expected} samples: samples were lost, nothing is measured")
    if t.size > 1 and float(np.max(np.diff(t))) > 1.5 / rate_hz:
        raise AnalysisError("the window has a gap in its samples: nothing is measured from it")
