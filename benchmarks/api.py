"""The design API on a real server: requests/s and latency, beside the same work done in-process.

Run: ``.venv/bin/python benchmarks/api.py`` (``--quick`` for fewer requests).

For each endpoint, N sequential requests over one keep-alive connection give
p50, p99 and requests/s; the same computation called in this process through
``gantry_core`` gives the cost of the work itself, and the ratio is what HTTP,
validation and JSON add.
"""

from __future__ import annotations

import argparse
import time

import control as ct
import httpx
import numpy as np
from _server import server
from twin import K8 as TWIN_K8
from twin import TARGET, lean_closed_loop

from backend.web.routers.design import gain_warnings
from gantry_core import GantryParams, LinearModel, frequency_response, place_gains
from gantry_core.twin import IntegralTracker, Regulator, Scenario, simulate, simulate_batch

MODEL = LinearModel.from_params()
POLES = ["-1.8182+1.9067j", "-1.8182-1.9067j", -10, -20]
K5 = [40.132, -63.951, 19.301, 2.166]
K8 = [float(k) for k in TWIN_K8]
CASES = {
    "POST /api/gains (Table 5 poles)": (
        "/api/gains", {"controller": "regulator", "poles": POLES},
        lambda: gain_warnings(GantryParams(), place_gains(MODEL, [-1.8182 + 1.9067j, -1.8182 - 1.9067j, -10, -20]),
                              "regulator")),  # the endpoint also runs the twin's 8 s tap for its warnings
    "POST /api/bode (500 points)": (
        "/api/bode", {"omega_min_rad_s": 0.5, "omega_max_rad_s": 50, "points": 500},
        lambda: frequency_response(MODEL, np.logspace(np.log10(0.5), np.log10(50), 500))),
    "POST /api/simulate (10 s tap, 200 Hz out)": (
        "/api/simulate", {"controller": {"type": "regulator", "K": K5}, "tap": {"alpha_dot_rad_s": 1.5708, "at_s": 0.5},
                          "duration_s": 10},
        lambda: simulate(Regulator(K5), Scenario(10.0, tap_alpha_dot_rad_s=1.5708, tap_at_s=0.5),
                         output_rate_hz=200.0)),
    "POST /api/simulate (30 s step, 200 Hz out)": (
        "/api/simulate", {"controller": {"type": "integral", "K": K8, "target_m": 0.5}, "duration_s": 30},
        lambda: simulate(IntegralTracker(K8, 0.5), Scenario(30.0), output_rate_hz=200.0)),
    "POST /api/simulate (30 s step, 200 Hz, f32)": (
        "/api/simulate", {"controller": {"type": "integral", "K": K8, "target_m": 0.5}, "duration_s": 30,
                          "encoding": "f32"},
        lambda: simulate(IntegralTracker(K8, 0.5), Scenario(30.0), output_rate_hz=200.0)),
    "POST /api/simulate/batch (100 designs x 10 s)": (
        "/api/simulate/batch", {"designs": [{"type": "regulator", "K": K5}] * 100,
                                "tap": {"alpha_dot_rad_s": 1.5708, "at_s": 0.5}, "duration_s": 10},
        lambda: simulate_batch([Regulator(K5)] * 100, Scenario(10.0, tap_alpha_dot_rad_s=1.5708, tap_at_s=0.5))),
}


def timed(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    n = 20 if ap.parse_args().quick else 200
    best: dict[str, float] = {}
    with server() as (base, _), httpx.Client(base_url=base, timeout=60) as client:
        print(f"{'endpoint':48s} {'p50 ms':>8s} {'p99 ms':>8s} {'req/s':>7s} {'in-process ms':>14s} {'ratio':>6s}")
        for name, (path, body, local) in CASES.items():
            reps = n if "batch" not in name else max(5, n // 20)

            def call(path=path, body=body):
                r = client.post(path, json=body)
                r.raise_for_status()

            for _ in range(3):
                call()
                local()
            http, lib = timed(call, reps), timed(local, reps)
            p50 = np.percentile(http, 50)
            print(f"{name:48s} {1e3 * p50:8.2f} {1e3 * np.percentile(http, 99):8.2f} {1 / http.mean():7.1f}"
                  f" {1e3 * np.percentile(lib, 50):14.2f} {p50 / np.percentile(lib, 50):6.1f}")
            if "30 s" in name:
                best[name] = float(http.min())
        # the same 30 s run in python-control (its best case, as in twin.py), in this process
        t = np.arange(30001) / 1000.0
        pc = min(timed(lambda: ct.input_output_response(lean_closed_loop(), t, TARGET * np.ones_like(t),
                                                        np.zeros(5)), 3))
        print(f"python-control input_output_response, the same 30 s run (best of 3): {1e3 * pc:.1f} ms")
        for name, b in best.items():
            print(f"  {name}: best {1e3 * b:.2f} ms, {pc / b:5.1f}x faster than python-control")


if __name__ == "__main__":
    main()
