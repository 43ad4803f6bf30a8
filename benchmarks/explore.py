"""The design explorer's speed: designs per second, a 50 x 50 map, auto-tune.

Run: ``.venv/bin/python benchmarks/explore.py`` (``--quick`` for a smaller map).

1. Designs per second for the lab's 8 s tap test (part iii, regulator): the
   explorer's batch (gains by batch Ackermann, the batch twin across SIMD lanes
   and both cores, the verdicts), the same batch on the one-design kernel
   (``advance_batch``, the path before the lanes), one ``simulate`` call per
   design, and python-control per design (``input_output_response`` on the
   nonlinear loop with eq. (1) inlined, its best case, continuous feedback and
   no sensors), side by side in one process: each as a ratio to python-control.
2. A 50 x 50 map of 8 s runs: in-process, and through ``POST /api/explore`` on
   a real server (the time to the first cells and to the last), and the ratio
   of the two in the same run.

Every figure is printed with the machine's load average beside it (the machine
is shared: compare the ratios, not the seconds, across runs).
3. Auto-tune for parts (iii) and (iv): twin runs used and wall time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable

import control as ct
import httpx
import numpy as np
from _server import server
from twin import eq1_inlined

from gantry_core import GantryParams, LinearModel, place_gains
from gantry_core.explore import (
    REPORT_DESIGNS,
    GridAxis,
    autotune,
    design_of,
    evaluate,
    grid_designs,
    scenario,
)
from gantry_core.twin import Regulator, RigConfig, simulate

P = GantryParams()
MODEL = LinearModel.from_params(P)
RIG = RigConfig()
BASE5 = design_of(REPORT_DESIGNS["table 5"][1])


def lean_loop(K: np.ndarray, x_ref: float) -> ct.NonlinearIOSystem:
    """The regulator's loop with eq. (1) inlined on floats and the 10 V clamp: python-control's fastest form."""
    accel = eq1_inlined(P)
    k = [float(v) for v in K]

    def rhs(t, z, u, params):
        x, al, xd, ad = z
        v = max(-10.0, min(10.0, -(k[0] * (x - x_ref) + k[1] * al + k[2] * xd + k[3] * ad)))
        xdd, add = accel(al, xd, ad, v)
        return [xd, ad, xdd, add]

    return ct.nlsys(rhs, lambda t, z, u, params: z[:2], inputs=1, outputs=2, states=4, name="lean")


def load() -> str:
    return "load " + " ".join(f"{v:.1f}" for v in os.getloadavg())


def best_of(fn: Callable[[], object], repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def per_second(n: int) -> None:
    designs = grid_designs(BASE5, GridAxis("zeta", 0.5, 0.9, int(math.sqrt(n))),
                           GridAxis("omega_n_rad_s", 2.0, 5.0, int(math.sqrt(n))))
    evaluate(designs[:4], "regulator")  # load the kernels outside the timing
    t_batch = best_of(lambda: evaluate(designs, "regulator"), 3) / len(designs)

    simulate_module = sys.modules["gantry_core.twin.simulate"]  # (gantry_core.twin.simulate is the function)
    fits = simulate_module.lanes_fit
    simulate_module.lanes_fit = lambda *a: False  # the one-design kernel, as before the lanes
    try:
        evaluate(designs[:2], "regulator")  # its kernel loaded outside the timing too
        part = designs[:: max(1, len(designs) // 500)]
        t_kernel = best_of(lambda: evaluate(part, "regulator"), 2) / len(part)
    finally:
        simulate_module.lanes_fit = fits

    scen, mid = scenario("regulator", RIG)
    some = designs[:: max(1, len(designs) // 40)]
    t0 = time.perf_counter()
    for d in some:
        simulate(Regulator(place_gains(MODEL, d.poles()), mid), scen, P, RIG, output_rate_hz=100.0)
    t_one = (time.perf_counter() - t0) / len(some)

    t = np.arange(8001) / 1000.0
    few = designs[:: max(1, len(designs) // 5)][:5]
    t0 = time.perf_counter()
    for d in few:
        K = place_gains(MODEL, d.poles())
        ct.input_output_response(lean_loop(K, mid), t, 0 * t, [mid, 0.0, 0.0, math.pi / 2])  # just after the tap
    t_pc = (time.perf_counter() - t0) / len(few)
    print(f"1. designs per second, the lab's 8 s tap test ({len(designs)} designs in the batch, best of 3; {load()})")
    print(f"   explorer batch (batch gains + lanes twin + verdicts)   {1 / t_batch:9.0f} designs/s"
          f"   {t_pc / t_batch:6.0f}x python-control")
    print(f"   the same on the one-design kernel (advance_batch)      {1 / t_kernel:9.0f} designs/s"
          f"   {t_pc / t_kernel:6.0f}x python-control   (the lanes: {t_kernel / t_batch:4.1f}x)")
    print(f"   one simulate() per design                            {1 / t_one:9.0f} designs/s"
          f"   {t_pc / t_one:6.0f}x python-control")
    print(f"   python-control input_output_response per design     {1 / t_pc:9.1f} designs/s"
          f"        1x")
    return None


def big_map(n: int) -> None:
    x, y = GridAxis("zeta", 0.4, 1.0, n), GridAxis("omega_n_rad_s", 1.0, 8.0, n)
    designs = grid_designs(BASE5, x, y)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        cells = evaluate(designs, "regulator")
        best = min(best, time.perf_counter() - t0)
    ok = sum(c.feasible for c in cells)
    print(f"2. a {n} x {n} map of 8 s runs (regulator, zeta x omega_n): {len(cells)} designs, {ok} feasible")
    print(f"   in-process (best of 3)               {best:6.2f} s   {len(cells) / best:6.0f} designs/s   ({load()})")
    body = {"controller": "regulator", "x": {"param": "zeta", "lo": 0.4, "hi": 1.0, "count": n},
            "y": {"param": "omega_n_rad_s", "lo": 1.0, "hi": 8.0, "count": n}}
    with server() as (base, _), httpx.Client(base_url=base, timeout=120) as c:
        deadline = time.monotonic() + 120
        while not c.get("/api/health").json().get("warm") and time.monotonic() < deadline:
            time.sleep(0.2)
        walls = []
        for _ in range(3):
            t0, first, size = time.perf_counter(), None, 0
            with c.stream("POST", "/api/explore", json=body) as r:
                for line in r.iter_lines():
                    size += len(line) + 1
                    if first is None and json.loads(line)["type"] == "cells":
                        first = time.perf_counter() - t0
            walls.append((time.perf_counter() - t0, first, size))
        wall, first, size = min(walls)
    print(f"   through POST /api/explore (best of 3) {wall:6.2f} s   first cells after {first:5.2f} s;"
          f" {size / 1024:6.0f} KiB streamed; {wall / best:4.2f}x in-process   ({load()})")


def tune() -> None:
    print(f"3. auto-tune (coarse 6 x 12 x 6 grid, then two local 5 x 5 x 5 grids; {load()})")
    for controller, name in (("regulator", "table 5"), ("integral", "table 8")):
        t0 = time.perf_counter()
        r = autotune(controller, design_of(REPORT_DESIGNS[name][1]))
        wall = time.perf_counter() - t0
        ref = evaluate([design_of(REPORT_DESIGNS[name][1])], controller)[0].metrics["settling_time_s"]
        got = r.best.metrics["settling_time_s"] if r.best else math.nan
        print(f"   {controller:9s}: {r.runs} twin runs in {wall:5.2f} s; settles in {got:.2f} s"
              f" ({name}: {ref:.2f} s); limited by {r.limited_by}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    per_second(400 if a.quick else 2500)
    big_map(20 if a.quick else 50)
    tune()


if __name__ == "__main__":
    main()
