"""Calibration: the model's uncertain parameters fitted to a rig's own records (pure: arrays in, numbers out).

Each record is what a run measured (the volts the rig applied, x_c and alpha, the state it started from, and
whether the cart was held). The twin, nonlinear as the rig, is driven by those very volts
(:func:`gantry_core.commission.replay`), and scipy's ``least_squares`` moves the parameters until its x_c and
alpha match the measured ones; the fit's covariance, ``(J^T J)^-1`` times the residuals' variance, gives each
parameter's standard error. Fitted by default: the cart's viscous friction B_eq, the pendulum's B_p and an
actuator gain (the amplifier and the motor's torque constant together: what reaches the cart per volt). Others
can be asked for (``names``): any field of :class:`GantryParams` (M_p, l_p, ...).

Parameters are fitted as multipliers of the model's values (all near 1), so that B_eq ~ 5 and B_p ~ 0.002 are
the same size to the optimiser.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from .commission import replay
from .errors import AnalysisError
from .params import GantryParams
from .twin import RigConfig

GAIN = "gain"  # the actuator gain: not a GantryParams field, a multiplier of the volts
SIGMA_X_M, SIGMA_ALPHA_RAD = 1e-3, math.radians(0.2)  # residual weights: a mm of travel, two encoder counts


@dataclass(frozen=True)
class Record:
    """One run's measurement: the applied volts, x_c (m) and alpha (rad), one row per sample from x0."""

    volts: NDArray[np.float64]
    x_m: NDArray[np.float64]
    alpha_rad: NDArray[np.float64]
    x0: tuple[float, float, float, float]
    hold_cart: bool = False

    @staticmethod
    def of(volts: ArrayLike, x_m: ArrayLike, alpha_rad: ArrayLike, x0: Sequence[float],
           hold_cart: bool = False) -> Record:
        v, x, a = (np.asarray(q, dtype=float) for q in (volts, x_m, alpha_rad))
        if not v.shape == x.shape == a.shape or v.ndim != 1 or v.size < 10:
            raise AnalysisError("a record needs volts, x_m and alpha_rad of one length (at least 10 samples)")
        return Record(v, x, a, (float(x0[0]), float(x0[1]), float(x0[2]), float(x0[3])), hold_cart)


@dataclass(frozen=True)
class Calibration:
    names: tuple[str, ...]
    model: dict[str, float]  # the values the fit started from
    fitted: dict[str, float]
    std: dict[str, float]  # standard errors
    rms_before: dict[str, float]  # residual RMS, x_c in m and alpha in rad, with the model's values
    rms_after: dict[str, float]
    evaluations: int  # twin runs of all the records (each least-squares step and its Jacobian's differences)
    params: GantryParams = field(repr=False)  # the model with the fitted values (the gain apart)

    @property
    def gain(self) -> float:
        return self.fitted.get(GAIN, 1.0)


def _params(base: GantryParams, names: Sequence[str], values: Sequence[float]) -> tuple[GantryParams, float]:
    kw = {n: v for n, v in zip(names, values, strict=True) if n != GAIN}
    gain = dict(zip(names, values, strict=True)).get(GAIN, 1.0)
    return dataclasses.replace(base, **kw), gain


def predict(record: Record, params: GantryParams, rig: RigConfig, gain: float = 1.0) -> NDArray[np.float64]:
    """The twin's x_c and alpha (unquantised) for a record's volts, from its start state."""
    return replay(gain * record.volts, record.x0, params, rig, hold_cart=record.hold_cart, quantise=False)


def _rms(records: Sequence[Record], params: GantryParams, rig: RigConfig, gain: float) -> dict[str, float]:
    ex, ea = [], []
    for r in records:
        p = predict(r, params, rig, gain)
        ex.append(p[:, 0] - r.x_m)
        ea.append(p[:, 1] - r.alpha_rad)
    return {"x_m": float(np.sqrt(np.mean(np.concatenate(ex) ** 2))),
            "alpha_rad": float(np.sqrt(np.mean(np.concatenate(ea) ** 2)))}


def fit(records: Sequence[Record], params: GantryParams | None = None, rig: RigConfig | None = None,
        names: Sequence[str] = ("B_eq", "B_p", GAIN), every: int = 5, max_evaluations: int = 60) -> Calibration:
    """Least squares on the nonlinear twin: the parameters ``names`` that make its response to the records'
    volts match what was measured (residuals every ``every``-th sample, weighted by SIGMA_X_M and
    SIGMA_ALPHA_RAD; a held cart's x_c is not a residual). At most ``max_evaluations`` least-squares steps, each
    of len(names) + 1 twin runs of the records."""
    params, rig = params or GantryParams(), rig or RigConfig()
    if not records:
        raise AnalysisError("calibration needs at least one record")
    fields = {f.name for f in dataclasses.fields(GantryParams)}
    bad = [n for n in names if n != GAIN and n not in fields]
    if bad:
        raise AnalysisError(f"cannot fit {bad}: the parameters are {sorted(fields)} and {GAIN!r}")
    start = np.array([1.0 if n == GAIN else float(getattr(params, n)) for n in names])

    calls = [0]  # every evaluation of the twin, the Jacobian's finite differences included

    def residuals(m: NDArray[np.float64]) -> NDArray[np.float64]:
        calls[0] += 1
        p, gain = _params(params, names, (start * m).tolist())
        out = []
        for r in records:
            pr = predict(r, p, rig, gain)[::every]
            out.append((pr[:, 1] - r.alpha_rad[::every]) / SIGMA_ALPHA_RAD)
            if not r.hold_cart:
                out.append((pr[:, 0] - r.x_m[::every]) / SIGMA_X_M)
        res = np.concatenate(out)
        return np.where(np.isfinite(res), res, 1e6)

    sol = least_squares(residuals, np.ones(len(names)), bounds=(0.05, 20.0), x_scale=1.0, diff_step=1e-4,
                        max_nfev=max_evaluations)
    dof = max(1, sol.fun.size - len(names))
    s2 = float(sol.fun @ sol.fun) / dof
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * s2
        std_m = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        std_m = np.full(len(names), np.nan)
    values = start * sol.x
    fitted_p, gain = _params(params, names, values.tolist())
    return Calibration(tuple(names), dict(zip(names, start.tolist(), strict=True)),
                       dict(zip(names, values.tolist(), strict=True)), dict(zip(names, (start * std_m).tolist(), strict=True)),
                       _rms(records, params, rig, 1.0), _rms(records, fitted_p, rig, gain), calls[0], fitted_p)
