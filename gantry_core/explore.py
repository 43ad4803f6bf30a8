"""The design explorer: which pole designs the rig can carry, and the fastest one that fits (pure, no I/O).

A *design* is a dominant pair (zeta, omega_n) plus extra poles, a base pattern
scaled by ``extra_scale`` (Table 5: -1.82 +/- 1.91j with -10, -20). A *map*
runs a grid of designs over two of the three parameters on the batch twin, in
the lab's scenario: the tap of part (iii) for the regulator, the 0.5 m move of
part (iv) for the integral controller. Each cell gets the twin's metrics and a
verdict against :class:`Constraints` (voltage, travel, chatter, overshoot,
settling), which the linear model cannot give: saturation, quantisation and the
filtered velocity estimate decide it.

:func:`autotune` searches the same space (a coarse grid, then local grids around
the best) for the feasible design with the shortest settling time, and says
which constraint stops it going faster.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .design import Controller, design_matrices
from .errors import ParameterError
from .model import LinearModel
from .params import GantryParams
from .twin import IntegralTracker, Regulator, RigConfig, Scenario, simulate_batch
from .twin.config import ControllerSpec

ArrayLikePoles = NDArray[np.complex128] | Sequence[Sequence[complex]]
Axis = Literal["zeta", "omega_n_rad_s", "extra_scale"]
AXES: tuple[Axis, ...] = ("zeta", "omega_n_rad_s", "extra_scale")
MAX_CELLS = 2500  # a 50 x 50 map: 1-2 s on 2 cores (benchmarks/explore.py)
TAP_RAD_S = math.pi / 2  # the lab's tap (report part iii)
TARGET_M = 0.5  # the lab's move (report part iv)
DURATION_S = 8.0
TAP_AT_S = 0.5

# the report's designs (Tables 5, 7 and 8), as the map places them
REPORT_DESIGNS: dict[str, tuple[Controller, tuple[complex, ...]]] = {
    "table 5": ("regulator", (-1.8182 + 1.9067j, -1.8182 - 1.9067j, -10, -20)),
    "table 7": ("integral", (-1.8182 + 1.9067j, -1.8182 - 1.9067j, -10, -20, -30)),
    "table 8": ("integral", (-2 + 2j, -2 - 2j, -7 + 3j, -7 - 3j, -10)),
}


@dataclass(frozen=True)
class Design:
    """Poles = the dominant pair from (zeta, omega_n) + ``extra_scale`` times ``extra_poles``."""

    zeta: float
    omega_n_rad_s: float
    extra_poles: tuple[complex, ...]
    extra_scale: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.zeta) and 0 < self.zeta <= 1):
            raise ParameterError(f"zeta must be in (0, 1], got {self.zeta}")
        for name in ("omega_n_rad_s", "extra_scale"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {value}")
        object.__setattr__(self, "extra_poles", tuple(complex(p) for p in self.extra_poles))

    def poles(self) -> NDArray[np.complex128]:
        s, w = -self.zeta * self.omega_n_rad_s, self.omega_n_rad_s * math.sqrt(max(0.0, 1 - self.zeta**2))
        return np.array([complex(s, w), complex(s, -w), *(self.extra_scale * p for p in self.extra_poles)])

    def at(self, **values: float) -> Design:
        return replace(self, **values)  # type: ignore[arg-type]


def design_of(poles: Sequence[complex], base_extra: Sequence[complex] | None = None) -> Design:
    """The design a pole set is: its slowest complex pair is the dominant one; the rest are the extras.

    With ``base_extra`` the extras are expressed as that pattern's scale: the ratio of the geometric means of
    the extras' magnitudes (the m-th root of their polynomial's constant term, which sets the gains' size), so a
    design with a different pattern lands where its extras are as fast overall.
    """
    ps = [complex(p) for p in poles]
    pairs = [p for p in ps if p.imag > 0]
    if not pairs:
        raise ParameterError("a design needs a complex pair as its dominant poles")
    dom = max(pairs, key=lambda p: p.real)  # the slowest
    rest = list(ps)
    rest.remove(dom)
    partner = next((p for p in rest if abs(p - dom.conjugate()) < 1e-9 * max(1.0, abs(dom))), None)
    if partner is None:
        raise ParameterError(f"the dominant pole {dom} has no conjugate partner in the set")
    rest.remove(partner)
    w = abs(dom)
    zeta = -dom.real / w
    if base_extra is None:
        return Design(zeta, w, tuple(rest))
    def speed(ps: Sequence[complex]) -> float:
        return float(np.exp(np.mean(np.log(np.abs(np.asarray(ps, dtype=complex))))))

    scale = speed(rest) / speed(base_extra)
    return Design(zeta, w, tuple(complex(p) for p in base_extra), scale)


# ---- gains for many designs at once --------------------------------------------------------------------------------


def batch_gains(model: LinearModel, poles: ArrayLikePoles, controller: Controller) -> NDArray[np.float64]:
    """Gains (N, n) placing each row of ``poles`` (N, n), by Ackermann's formula on all rows at once.

    Written here rather than calling ``place_gains`` per design: python-control's ``place`` costs ~0.3 ms a
    design (a 50 x 50 map would spend 0.8 s in it) and refuses repeated poles (zeta = 1). For one input
    Ackermann is exact: ``K = e_n' C^-1 phi(A)``, and ``phi(A) = sum_k c_k A^k`` is linear in the desired
    polynomial's coefficients, so ``K = c @ Q`` with ``Q[k] = e_n' C^-1 A^k`` computed once. Checked against
    python-control's ``place`` in ``tests/core/test_explore.py``.
    """
    A, B = design_matrices(model, controller)
    n = A.shape[0]
    P = np.asarray(poles, dtype=complex)
    if P.ndim != 2 or P.shape[1] != n:
        raise ParameterError(f"the {controller} needs {n} poles per design, got an array of shape {P.shape}")
    C = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    q = np.linalg.solve(C.T, np.eye(n)[-1])  # e_n' C^-1
    Q = np.array([q @ np.linalg.matrix_power(A, k) for k in range(n + 1)])  # (n+1, n)
    coef = np.ones((P.shape[0], 1), dtype=complex)  # monic polynomial, highest power first
    for j in range(n):
        coef = np.hstack([coef, np.zeros((P.shape[0], 1))]) - np.hstack([np.zeros((P.shape[0], 1)),
                                                                          coef * P[:, j : j + 1]])
    c = coef.real[:, ::-1]  # c_0 .. c_n, lowest power first
    return c @ Q


# ---- the lab's scenarios and the verdict -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Constraints:
    """What a design must meet on the twin to be called feasible."""

    v_margin: float = 0.9  # peak |V| at most this share of v_max
    chatter_v: float = 0.5  # voltage rms over the last 2 s (at rest) at most this
    overshoot_pct: float = 5.0  # cart overshoot of the integral controller's move
    settle_by_s: float | None = None  # must settle within the run (None: the run's length less 1 s)

    def __post_init__(self) -> None:
        if not (0 < self.v_margin <= 1):
            raise ParameterError(f"v_margin must be in (0, 1], got {self.v_margin}")
        for name in ("chatter_v", "overshoot_pct"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {getattr(self, name)}")


def window_centre(rig: RigConfig) -> float:
    lo, hi = rig.window_m
    return 0.5 * (lo + hi)


def scenario(controller: Controller, rig: RigConfig, duration_s: float = DURATION_S) -> tuple[Scenario, float]:
    """The lab's test: (scenario, x_ref or target). The tap happens mid-window (it needs room both ways)."""
    if controller == "regulator":
        mid = window_centre(rig)
        return Scenario(duration_s, tap_alpha_dot_rad_s=TAP_RAD_S, tap_at_s=TAP_AT_S,
                        initial_state=(mid, 0.0, 0.0, 0.0)), mid
    return Scenario(duration_s), TARGET_M


def settling_s(controller: Controller, m: dict[str, float]) -> float:
    """The figure auto-tune minimises: alpha's settling after the tap (from the tap), or the later of alpha's and
    the cart's settling after the move."""
    if controller == "regulator":
        return m["alpha_settling_time_s"] - TAP_AT_S
    return max(m["alpha_settling_time_s"], m["x_settling_time_s"])


def verdict(controller: Controller, metrics: dict[str, float], event_kinds: Sequence[str], rig: RigConfig,
            cons: Constraints, duration_s: float) -> list[str]:
    """The constraints a run breaks, by name: voltage, travel, chatter, overshoot, settling (empty: feasible)."""
    broken = []
    if "voltage_saturation" in event_kinds or "bad_command" in event_kinds \
            or metrics["peak_voltage_v"] > cons.v_margin * rig.v_max:
        broken.append("voltage")
    if "x_limit" in event_kinds or "end_stop" in event_kinds:
        broken.append("travel")
    if metrics["voltage_std_last_2s_v"] > cons.chatter_v:
        broken.append("chatter")
    if controller == "integral" and not metrics["x_overshoot_pct"] <= cons.overshoot_pct:
        broken.append("overshoot")
    limit = cons.settle_by_s if cons.settle_by_s is not None else duration_s - 1.0
    if not settling_s(controller, metrics) <= limit:
        broken.append("settling")
    return broken


METRICS = ("settling_time_s", "alpha_settling_time_s", "peak_voltage_v", "chatter_v", "max_travel_m",
           "x_overshoot_pct", "peak_alpha_deg")


@dataclass(frozen=True)
class Evaluated:
    """One design on the twin: its poles, gains, metrics (see METRICS) and the constraints it breaks."""

    design: Design
    K: tuple[float, ...]
    metrics: dict[str, float]
    broken: list[str]

    @property
    def feasible(self) -> bool:
        return not self.broken


def evaluate(designs: Sequence[Design], controller: Controller, params: GantryParams | None = None,
             rig: RigConfig | None = None, cons: Constraints | None = None,
             duration_s: float = DURATION_S) -> list[Evaluated]:
    """Every design in the lab's scenario on the batch twin."""
    params, rig, cons = params or GantryParams(), rig or RigConfig(), cons or Constraints()
    n = 4 if controller == "regulator" else 5
    for d in designs:
        if len(d.extra_poles) != n - 2:
            raise ParameterError(f"the {controller} needs {n - 2} extra poles, got {len(d.extra_poles)}")
    if not designs:
        return []
    P = np.array([d.poles() for d in designs])
    Ks = batch_gains(LinearModel.from_params(params), P, controller)
    scen, ref = scenario(controller, rig, duration_s)
    specs: list[ControllerSpec] = [Regulator(tuple(K), ref) if controller == "regulator" else
                                   IntegralTracker(tuple(K), ref) for K in Ks]
    out = []
    for d, K, r in zip(designs, Ks, simulate_batch(specs, scen, params, rig, output_rate_hz=100.0), strict=True):
        m = r.metrics
        x0 = float(scen.start_state()[0])
        travel = max(m["x_max_m"] - x0, x0 - m["x_min_m"])  # from where the cart was when the test began
        metrics = {
            "settling_time_s": settling_s(controller, m),
            "alpha_settling_time_s": m["alpha_settling_time_s"] - (TAP_AT_S if controller == "regulator" else 0),
            "peak_voltage_v": m["peak_voltage_v"],
            "chatter_v": m["voltage_std_last_2s_v"],
            "max_travel_m": travel,
            "x_overshoot_pct": m.get("x_overshoot_pct", math.nan),
            "peak_alpha_deg": math.degrees(m["peak_alpha_rad"]),
        }
        broken = verdict(controller, m, [e.kind for e in r.events], rig, cons, duration_s)
        out.append(Evaluated(d, tuple(float(k) for k in K), metrics, broken))
    return out


# ---- the map -------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GridAxis:
    param: Axis
    lo: float
    hi: float
    count: int

    def __post_init__(self) -> None:
        if self.param not in AXES:
            raise ParameterError(f"an axis is one of {', '.join(AXES)}, got {self.param!r}")
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and 0 < self.lo < self.hi):
            raise ParameterError(f"the {self.param} axis needs 0 < lo < hi, got {self.lo} to {self.hi}")
        if self.param == "zeta" and self.hi > 1:
            raise ParameterError(f"zeta's axis must stay at or below 1, got {self.hi}")
        if not 2 <= self.count <= 100:
            raise ParameterError(f"an axis has 2 to 100 points, got {self.count}")

    def values(self) -> NDArray[np.float64]:
        return np.linspace(self.lo, self.hi, self.count)


def grid_designs(base: Design, x: GridAxis, y: GridAxis) -> list[Design]:
    """Row-major (y outer, x inner) designs of a map; x and y must be different parameters."""
    if x.param == y.param:
        raise ParameterError(f"the two axes must be different parameters, both are {x.param}")
    if x.count * y.count > MAX_CELLS:
        raise ParameterError(f"{x.count} x {y.count} = {x.count * y.count} cells is more than the cap of "
                             f"{MAX_CELLS} cells (50 x 50)")
    return [base.at(**{x.param: float(xv), y.param: float(yv)}) for yv in y.values() for xv in x.values()]


def locate(design: Design, x: GridAxis, y: GridAxis) -> tuple[int, int]:
    """(column, row) of the cell nearest the design's coordinates on the map."""
    def nearest(axis: GridAxis) -> int:
        return int(np.argmin(np.abs(axis.values() - getattr(design, axis.param))))

    return nearest(x), nearest(y)


# ---- auto-tune ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TuneResult:
    best: Evaluated | None
    runs: int
    limited_by: str  # the constraint faster designs break, or "the search range"
    explanation: str
    faster_broken: dict[str, int] = field(default_factory=dict)


SEARCH = {"zeta": (0.5, 1.0), "omega_n_rad_s": (1.0, 8.0), "extra_scale": (0.4, 2.5)}
COARSE, REFINE, LOCAL = (6, 12, 6), 2, 5  # the coarse grid, how many local grids, their points per axis
SEARCH_FLOOR = {"zeta": 0.05, "omega_n_rad_s": 0.1, "extra_scale": 0.05}
SEARCH_CEILING = {"zeta": 1.0, "omega_n_rad_s": math.inf, "extra_scale": math.inf}


def autotune_runs(coarse: tuple[int, int, int] = COARSE, refine: int = REFINE) -> int:
    """The most twin runs an autotune makes (a CPU budget can be checked before it starts)."""
    return math.prod(coarse) + refine * LOCAL**3


def autotune(controller: Controller, base: Design, params: GantryParams | None = None, rig: RigConfig | None = None,
             cons: Constraints | None = None, coarse: tuple[int, int, int] = COARSE, refine: int = REFINE,
             duration_s: float = DURATION_S) -> TuneResult:
    """The feasible design with the shortest settling time: a coarse grid over (zeta, omega_n, extra_scale),
    then ``refine`` local 5 x 5 x 5 grids around the best, each half the previous spacing."""
    rig, cons = rig or RigConfig(), cons or Constraints()
    axes: dict[str, NDArray[np.float64]] = {a: np.linspace(*SEARCH[a], c) for a, c in zip(AXES, coarse, strict=True)}
    runs, seen = 0, []

    def run(grid: Mapping[str, NDArray[np.float64]]) -> list[Evaluated]:
        nonlocal runs
        ds = [base.at(zeta=float(z), omega_n_rad_s=float(w), extra_scale=float(s))
              for z in grid["zeta"] for w in grid["omega_n_rad_s"] for s in grid["extra_scale"]]
        runs += len(ds)
        ev = evaluate(ds, controller, params, rig, cons, duration_s)
        seen.extend(ev)
        return ev

    run(axes)
    step = {a: float(v[1] - v[0]) for a, v in axes.items()}
    for _ in range(refine):
        best = _best(seen)
        if best is None:
            break
        step = {a: s / 2 for a, s in step.items()}
        offsets = np.arange(LOCAL) - LOCAL // 2
        run({a: np.unique(np.clip(getattr(best.design, a) + step[a] * offsets, SEARCH_FLOOR[a], SEARCH_CEILING[a]))
             for a in AXES})
    best = _best(seen)
    if best is None:
        return TuneResult(None, runs, "everything", "no design in the search range meets the constraints "
                                                     f"({_summary(cons, rig)})")
    t_best = best.metrics["settling_time_s"]
    faster = [e for e in seen if not e.feasible and e.metrics["settling_time_s"] < t_best]
    counts = Counter(b for e in faster for b in e.broken if b != "settling")
    if not counts:
        return TuneResult(best, runs, "the search range", f"settles in {t_best:.2f} s; nothing faster was found in "
                                                          "the search range", {})
    limit = counts.most_common(1)[0][0]
    why = {"voltage": f"peak voltage above {cons.v_margin * rig.v_max:g} V",
           "travel": "leaving the travel window", "chatter": f"voltage chatter above {cons.chatter_v:g} V rms",
           "overshoot": f"cart overshoot above {cons.overshoot_pct:g} %"}[limit]
    return TuneResult(best, runs, limit,
                      f"settles in {t_best:.2f} s with a {best.metrics['peak_voltage_v']:.1f} V peak; the "
                      f"{len(faster)} faster designs tried break a constraint, most often {why} "
                      f"({counts[limit]} of them)", dict(counts))


def _best(seen: Sequence[Evaluated]) -> Evaluated | None:
    ok = [e for e in seen if e.feasible]
    return min(ok, key=lambda e: e.metrics["settling_time_s"]) if ok else None


def _summary(cons: Constraints, rig: RigConfig) -> str:
    return (f"|V| <= {cons.v_margin * rig.v_max:g} V, chatter <= {cons.chatter_v:g} V rms, travel inside the window, "
            f"overshoot <= {cons.overshoot_pct:g} %")
