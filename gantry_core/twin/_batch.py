"""The batch's two fast paths: the lanes kernel on every core, and the metrics of many runs at once.

:func:`run_lanes` splits the designs into blocks of :data:`LANE_BLOCK` and lets one thread a core take the
next block when it is done with one (the kernel releases the GIL). Blocks taken in turn, not halves handed
out: a core that another process holds for a while (a rig's loop, another request) takes fewer blocks instead
of holding up the whole batch.

:func:`batch_metrics` is ``simulate._metrics`` on rows of runs, numpy over the (runs, samples) arrays
instead of one Python call per run: the same definitions as :mod:`gantry_core.metrics` (the disturbance and
peak-error settling times, the initial-to-final one of the integral controller's move), the same operations
on each row; a NaN (with its reason) comes from :mod:`gantry_core.metrics` itself. Checked against
``simulate._metrics`` in ``tests/core/test_twin_lanes.py``.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
from numpy.typing import NDArray

from ..metrics import Metric, settling_time_disturbance, settling_time_initial_final, settling_time_peak_error
from . import _lanes
from .config import Balance, ControllerSpec, IntegralTracker

LANE_BLOCK = 32  # designs a kernel call: 8 AVX2 steps of 4, its state (31 rows) in the L1 cache


def run_lanes(n: int, X: NDArray[np.float64], CS: NDArray[np.float64], ST: NDArray[np.float64],
              CTRL: NDArray[np.float64], plant: tuple[NDArray[np.float64], ...], k_tap: int, tap: float,
              every: int, OUT: NDArray[np.float64], after: Callable[[int, int], None] | None = None) -> None:
    """advance_lanes over all rows, blocks handed to one thread a core as each finishes its last.

    ``after(lo, hi)`` runs in the same thread once rows lo:hi are done (the block's metrics): its Python holds
    the GIL while the other threads' kernels, which do not need it, run on.
    """
    phys, rv, fv = plant[0], plant[1], plant[2]
    N = X.shape[0]
    blocks = iter([(lo, min(N, lo + LANE_BLOCK)) for lo in range(0, N, LANE_BLOCK)])
    lock = threading.Lock()

    def work() -> None:
        while True:
            with lock:
                block = next(blocks, None)
            if block is None:
                return
            _lanes.advance_lanes(n, X, CS, ST, CTRL, phys, rv, fv, k_tap, tap, every, OUT, *block)
            if after is not None:
                after(*block)

    threads = min(_threads(), -(-N // LANE_BLOCK))
    if threads <= 1:
        work()
        return
    futures = [_executor().submit(work) for _ in range(threads - 1)]
    work()  # the calling thread is one of them
    for f in futures:
        f.result()


_POOL: list[ThreadPoolExecutor] = []
_POOL_LOCK = threading.Lock()
if hasattr(os, "register_at_fork"):  # a forked child has none of the parent's threads: it starts its own
    os.register_at_fork(after_in_child=_POOL.clear)


def _threads() -> int:
    """numba's thread count (NUMBA_NUM_THREADS, else the cores), read without starting its threading layer
    (numba.get_num_threads() starts it: threads the lanes never use)."""
    value = vars(numba.config).get("NUMBA_NUM_THREADS")  # (set at import from the environment; mypy sees no attribute)
    return max(1, int(value) if value else os.cpu_count() or 1)


def _executor() -> ThreadPoolExecutor:
    """The helper threads, started once (starting threads for every batch cost ~10 ms on a busy machine)."""
    with _POOL_LOCK:
        if not _POOL:
            _POOL.append(ThreadPoolExecutor(max(1, _threads() - 1), thread_name_prefix="twin-lanes"))
        return _POOL[0]


def _settled_after(t: NDArray[np.float64], err: NDArray[np.float64], threshold: NDArray[np.float64]
                   ) -> NDArray[np.float64]:
    """metrics._settled_after on each row of err (NaN where a row ends outside its band)."""
    outside = err > threshold[:, None]
    R = t.size
    last = R - 1 - np.argmax(outside[:, ::-1], axis=1)  # the last sample outside, where any is
    any_out = outside.any(axis=1)
    i = np.minimum(last, R - 2)
    rows = np.arange(err.shape[0])
    e0, e1 = err[rows, i], err[rows, i + 1]
    same = e0 == e1
    frac = np.where(same, 1.0, (e0 - threshold) / np.where(same, 1.0, e0 - e1))
    ts = t[i] + frac * (t[i + 1] - t[i])
    ts = np.where(any_out, ts, t[0])
    return np.where(any_out & (last == R - 1), np.nan, ts)


def batch_metrics(OUT: NDArray[np.float64], ST: NDArray[np.float64], controllers: Sequence[ControllerSpec],
                  band: float) -> list[tuple[dict[str, float], dict[str, str]] | None]:
    """The metrics of each run (rows of OUT and ST) and the reasons for any NaN among them, as ``_metrics``
    gives them; None for a run that only the one-run path takes (the balance, a non-finite record, an integral
    move that starts at its target)."""
    N = len(controllers)
    if N == 0 or OUT.shape[1] < 3:
        return [None] * N
    t = OUT[0, :, 0]
    x, alpha, v = OUT[:, :, 1], OUT[:, :, 2], OUT[:, :, 6]
    integral = np.array([isinstance(c, IntegralTracker) for c in controllers])
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.isfinite(x).all(axis=1) & np.isfinite(alpha).all(axis=1) & bool(np.all(np.isfinite(t)))
        ok &= np.array([not isinstance(c, Balance) for c in controllers])
        dev = np.abs(alpha)
        peak = dev.max(axis=1)
        alpha_settle = _settled_after(t, dev, band * peak)
        err = np.abs(np.degrees(alpha) - 0.5)  # the stepinfo rule: y_final 0.5 deg, 5 % of the peak error
        peak_err = err.max(axis=1)
        alpha_pe = _settled_after(t, err, 0.05 * peak_err)
        tail = t >= t[-1] - 2.0
        cols = [alpha_settle, alpha_pe, peak, ST[:, 0], ST[:, 1], x.min(axis=1), x.max(axis=1), x[:, -1],
                np.std(v[:, tail], axis=1), ST[:, 2]]
        # where a settling time is NaN, or its band degenerate (a zero peak, no step), the library says why
        redo = [np.isnan(alpha_settle) | (peak == 0.0), np.isnan(alpha_pe) | (peak_err == 0.0)]
        target = np.array([c.target_m if isinstance(c, IntegralTracker) else 0.0 for c in controllers])
        if integral.any():
            x0 = x[:, 0]
            span = target - x0
            cols.append(np.maximum(0.0, np.max((x - target[:, None]) / np.where(span == 0, 1.0, span)[:, None],
                                               axis=1) * 100.0))
            step = np.abs(span)
            x_settle = _settled_after(t, np.abs(x - target[:, None]), 0.02 * step)
            cols.append(x_settle)
            no_step = (step == 0.0) | (step <= 1e-6 * np.max(np.abs(x - x0[:, None]), axis=1))  # metrics._no_step
            redo.append(integral & (np.isnan(x_settle) | no_step))
            ok &= ~integral | (step >= 1e-3)  # (overshoot has no scale: the one-run path says so)
    rows = np.stack(cols, axis=1).tolist()
    again = np.stack(redo, axis=1).tolist()
    out: list[tuple[dict[str, float], dict[str, str]] | None] = []
    for d in range(N):
        if not ok[d]:
            out.append(None)
            continue
        m = dict(zip(_KEYS_INTEGRAL if integral[d] else _KEYS, rows[d], strict=False))
        reasons: dict[str, str] = {}
        if any(again[d]):
            if again[d][0]:
                m["alpha_settling_time_s"] = _why(reasons, "alpha_settling_time_s",
                                                  settling_time_disturbance(t, alpha[d], band))
            if again[d][1]:
                m["alpha_settling_time_peak_error_s"] = _why(
                    reasons, "alpha_settling_time_peak_error_s", settling_time_peak_error(t, np.degrees(alpha[d]), 0.5, 0.05))
            if len(again[d]) > 2 and again[d][2]:
                m["x_settling_time_s"] = _why(reasons, "x_settling_time_s",
                                              settling_time_initial_final(t, x[d], float(target[d]), 0.02))
        out.append((m, reasons))
    return out


_KEYS = ("alpha_settling_time_s", "alpha_settling_time_peak_error_s", "peak_alpha_rad", "peak_voltage_v",
         "max_abs_x_m", "x_min_m", "x_max_m", "x_final_m", "voltage_std_last_2s_v", "saturated_samples")
_KEYS_INTEGRAL = (*_KEYS, "x_overshoot_pct", "x_settling_time_s")


def _why(reasons: dict[str, str], name: str, metric: Metric) -> float:
    if metric.reason:
        reasons[name] = metric.reason
    return float(metric.value)
