"""Digital twin speed, side by side with python-control in one process.

Run: ``.venv/bin/python benchmarks/twin.py`` (add ``--quick`` for a short run).

1. One 30 s nonlinear closed-loop run at 1 kHz (part iv: Table 8's gains, 0.5 m
   step) against python-control's ``input_output_response`` on the same
   nonlinear closed loop with continuous feedback, built three ways: one
   ``nlsys`` with eq. (1) inlined on floats (the fastest python-control gets,
   the headline ratio), one on ``gantry_core.dynamics``, and the idiomatic
   ``interconnect`` of plant, integrator and gain blocks. Prints times, ratios and how
   far the trajectories are apart.
2. 1,000 designs x 10 s at 1 kHz in a batch (part iii: random stable pole sets
   around Table 5, a tap at 0.5 s): wall time, designs/s, and the ratio to
   python-control per design.
3. numba's compile time (a cold cache in a subprocess) and the warm load.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time

import control as ct
import numpy as np

from gantry_core import GantryParams, LinearModel, dynamics, place_gains
from gantry_core.twin import IntegralTracker, Regulator, RigConfig, Scenario, simulate, simulate_batch

P = GantryParams()
MODEL = LinearModel.from_params(P)
K8 = place_gains(MODEL, [-2 + 2j, -2 - 2j, -7 + 3j, -7 - 3j, -10], "integral")
TARGET = 0.5
IDEAL = RigConfig(K_EC=0.0, K_EP=0.0, velocity_filter=False)  # what python-control's loop sees


def best_of(fn, repeat: int) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def fused_closed_loop() -> ct.NonlinearIOSystem:
    """Plant eq. (1) and the integral law in one nlsys: state [x, alpha, xdot, alphadot, x5]."""

    def rhs(t, z, u, params):
        v = -float(K8 @ z)
        return [*dynamics(z[:4], v, P), u[0] - z[0]]

    return ct.nlsys(rhs, lambda t, z, u, params: z[:2], inputs=["u"], outputs=["x", "alpha"],
                    states=5, name="closed_loop")


def eq1_inlined(p: GantryParams):  # type: ignore[no-untyped-def]
    """Eq. (1) on Python floats, (alpha, xdot, alphadot, v) -> (xddot, alphaddot): python-control's best case."""
    M, m, l, J, B_eq, B_p, g = p.M_c, p.M_p, p.l_p, p.I_p, p.B_eq, p.B_p, p.g
    a, b = p.force_per_volt, p.back_emf_damping

    def accel(al, xd, ad, v):  # type: ignore[no-untyped-def]
        s, c = math.sin(al), math.cos(al)
        F = a * v - b * xd
        den = (M + m) * J + M * m * l * l + m * m * l * l * s * s
        xdd = (-(J + m * l * l) * B_eq * xd + m * l * B_p * c * ad + (m * m * l**3 + J * m * l) * s * ad * ad
               + (J + m * l * l) * F + m * m * l * l * g * c * s) / den
        add = (m * l * c * B_eq * xd - (M + m) * B_p * ad - (M + m) * m * g * l * s
               - m * m * l * l * s * c * ad * ad - m * l * c * F) / den
        return xdd, add

    return accel


def lean_closed_loop() -> ct.NonlinearIOSystem:
    """The fused loop with eq. (1) inlined on Python floats: python-control's best case."""
    accel = eq1_inlined(P)
    k = [float(v) for v in K8]

    def rhs(t, z, u, params):
        x, al, xd, ad, x5 = z
        v = -(k[0] * x + k[1] * al + k[2] * xd + k[3] * ad + k[4] * x5)
        xdd, add = accel(al, xd, ad, v)
        return [xd, ad, xdd, add, u[0] - x]

    return ct.nlsys(rhs, lambda t, z, u, params: z[:2], inputs=1, outputs=2, states=5, name="lean")


def interconnected_closed_loop() -> ct.InterconnectedSystem:
    """The same loop as a student builds it: plant, integrator and gain blocks joined by signal names."""
    plant = ct.nlsys(lambda t, x, u, params: dynamics(x, u[0], P), lambda t, x, u, params: x,
                     inputs=["v"], outputs=["xc", "alpha", "xcdot", "alphadot"], states=4, name="plant")
    integ = ct.nlsys(lambda t, x, u, params: [u[0] - u[1]], lambda t, x, u, params: x,
                     inputs=["u", "xc"], outputs=["x5"], states=1, name="integrator")
    law = ct.nlsys(None, lambda t, x, u, params: [-float(K8 @ u)],
                   inputs=["xc", "alpha", "xcdot", "alphadot", "x5"], outputs=["v"], name="law")
    return ct.interconnect([plant, integ, law], inplist=["u"], outlist=["xc", "alpha"])


def single_run(repeat: int) -> None:
    duration = 30.0
    t = np.arange(round(duration * 1000) + 1) / 1000.0
    u = TARGET * np.ones_like(t)
    controller = IntegralTracker(K8, TARGET)
    scenario = Scenario(duration)

    simulate(controller, scenario, P, IDEAL)  # compile / load outside the timing
    t_twin, r_ideal = best_of(lambda: simulate(controller, scenario, P, IDEAL), repeat)
    t_full, r_full = best_of(lambda: simulate(controller, scenario, P), repeat)
    t_lean, ref0 = best_of(lambda: ct.input_output_response(lean_closed_loop(), t, u, np.zeros(5)), repeat)
    t_fused, ref = best_of(lambda: ct.input_output_response(fused_closed_loop(), t, u, np.zeros(5)), repeat)
    t_inter, ref2 = best_of(lambda: ct.input_output_response(interconnected_closed_loop(), t, u, np.zeros(5)),
                            max(1, repeat // 2))

    print("1. one 30 s nonlinear closed-loop run at 1 kHz (Table 8 gains, 0.5 m step)")
    print(f"   twin, ideal sensors (same loop, sampled at 1 kHz)    {t_twin * 1e3:8.1f} ms")
    print(f"   twin, encoders + velocity filter + limits (default)  {t_full * 1e3:8.1f} ms")
    print(f"   python-control input_output_response, inlined eq. 1 {t_lean * 1e3:8.1f} ms"
          f"   ratio {t_lean / t_twin:5.1f}x  <- the headline: python-control's best case")
    print(f"   python-control, fused nlsys on gantry_core.dynamics  {t_fused * 1e3:8.1f} ms"
          f"   ratio {t_fused / t_twin:5.1f}x")
    print(f"   python-control input_output_response, interconnect   {t_inter * 1e3:8.1f} ms"
          f"   ratio {t_inter / t_twin:5.1f}x")
    for name, r in (("ideal", r_ideal), ("default", r_full)):
        dx = np.max(np.abs(r.x_m - ref.outputs[0][: r.x_m.size]))
        da = np.max(np.abs(r.alpha_rad - ref.outputs[1][: r.x_m.size]))
        peak_a = np.max(np.abs(ref.outputs[1]))
        print(f"   agreement ({name:7s}): max |dx| {dx * 1e3:6.3f} mm of {TARGET} m;"
              f" max |dalpha| {math.degrees(da):6.3f} deg = {100 * da / peak_a:5.2f} % of the peak")
    print(f"   the default twin, which does more than python-control's loop, is {t_lean / t_full:5.1f}x faster")
    d12 = max(np.max(np.abs(ref.outputs - ref2.outputs)), np.max(np.abs(ref.outputs - ref0.outputs)))
    print(f"   the three python-control builds differ by at most {d12:.2e}")


def random_designs(n: int, seed: int = 1) -> list[Regulator]:
    """Stable pole sets around Table 5's: the dominant pair's zeta and omega_n varied, two real poles."""
    rng = np.random.default_rng(seed)
    designs = []
    while len(designs) < n:
        zeta, wn = rng.uniform(0.5, 0.9), rng.uniform(2.0, 4.0)
        wd = wn * math.sqrt(1 - zeta**2)
        poles = [complex(-zeta * wn, wd), complex(-zeta * wn, -wd), -rng.uniform(6, 14), -rng.uniform(15, 30)]
        designs.append(Regulator(place_gains(MODEL, poles)))
    return designs


def batch(n: int, repeat: int) -> None:
    duration = 10.0
    designs = random_designs(n)
    scenario = Scenario(duration, tap_alpha_dot_rad_s=1.5708, tap_at_s=0.5)
    simulate_batch(designs[:4], Scenario(0.1))  # compile / load
    t_batch, res = best_of(lambda: simulate_batch(designs, scenario), repeat)
    feasible = sum(r.feasible for r in res)

    # python-control per design: the fused continuous loop of the regulator, tap as an initial alphadot
    t = np.arange(round(duration * 1000) + 1) / 1000.0
    K = np.asarray(designs[0].K)
    sys_ = ct.nlsys(lambda t, x, u, params: dynamics(x, -float(K @ x), P), None, inputs=0, states=4)
    t_pc, _ = best_of(lambda: ct.input_output_response(sys_, t, 0, [0, 0, 0, 1.5708]), repeat)
    print(f"2. {n} designs x {duration:g} s at 1 kHz in a batch ({os.cpu_count()} cores)")
    print(f"   twin batch: {t_batch:6.2f} s, {n / t_batch:8.0f} designs/s ({feasible} feasible)")
    print(f"   python-control, one design: {t_pc * 1e3:6.1f} ms -> {n * t_pc:6.1f} s for {n}"
          f"   ratio {n * t_pc / t_batch:5.1f}x")


def compile_time() -> None:
    code = ("import time; t0 = time.perf_counter(); "
            "from gantry_core.twin import simulate, simulate_batch, Regulator, Scenario; "
            "simulate(Regulator([40, -64, 19, 2]), Scenario(0.01)); "
            "simulate_batch([Regulator([40, -64, 19, 2])], Scenario(0.01)); "
            "print(time.perf_counter() - t0)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout)
        warm = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout)
    print("3. numba: import + first runs, cold cache (compile) "
          f"{cold:5.2f} s; warm cache (load) {warm:5.2f} s")
    # does numba earn its place? The very same kernel as plain Python (NUMBA_DISABLE_JIT), 3 s of the run
    code = ("import time, numpy as np; from gantry_core.twin import IntegralTracker, Scenario, simulate; "
            f"K = {[float(k) for k in K8]}; t0 = time.perf_counter(); "
            "simulate(IntegralTracker(K, 0.5), Scenario(3.0)); print(time.perf_counter() - t0)")
    plain = float(subprocess.run([sys.executable, "-c", code], env=dict(os.environ, NUMBA_DISABLE_JIT="1"),
                                 capture_output=True, text=True, check=True).stdout)
    jit, _ = best_of(lambda: simulate(IntegralTracker(K8, TARGET), Scenario(3.0)), 5)
    print(f"   the same kernel without numba: {1e6 * plain / 3000:6.1f} us per sample vs {1e6 * jit / 3000:5.2f} us"
          f" compiled ({plain / jit:5.0f}x): 30 s would take {10 * plain:5.1f} s instead of {10 * jit * 1e3:4.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and 100 designs")
    a = ap.parse_args()
    repeat = 1 if a.quick else 5
    single_run(repeat)
    batch(100 if a.quick else 1000, 1 if a.quick else 3)
    compile_time()


if __name__ == "__main__":
    main()
