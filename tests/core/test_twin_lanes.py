"""The batch's fast paths against the one-design kernel and the library: the designs across SIMD lanes
(``twin._lanes``), its polynomial sin and cos, and the metrics of many runs at once (``twin._batch``)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from gantry_core import LinearModel, place_gains
from gantry_core.twin import (
    Balance,
    IntegralTracker,
    Regulator,
    RigConfig,
    Scenario,
    ZeroVoltage,
    _lanes,
    simulate,
    simulate_batch,
)
from gantry_core.twin import _kernel as kn
from gantry_core.twin._batch import LANE_BLOCK, batch_metrics, run_lanes
from gantry_core.twin.simulate import _fresh_stats, _run_setup

SIM = sys.modules["gantry_core.twin.simulate"]  # the module (gantry_core.twin.simulate is the function)
MODEL = LinearModel.from_params()
PAIR = [-1.8182 + 1.9067j, -1.8182 - 1.9067j]
K5 = place_gains(MODEL, [*PAIR, -10, -20])
K8 = place_gains(MODEL, [-2 + 2j, -2 - 2j, -7 + 3j, -7 - 3j, -10], "integral")
K7 = place_gains(MODEL, [*PAIR, -10, -20, -30], "integral")


def test_sincos_is_the_c_librarys_to_an_ulp():
    rng = np.random.default_rng(1)
    xs = np.concatenate([rng.uniform(-4, 4, 20000), rng.uniform(-1e3, 1e3, 20000),
                         np.arange(-400, 400) * (math.pi / 2) + rng.uniform(-1e-9, 1e-9, 800),  # near k pi/2
                         [0.0, -0.0, 1e-300, math.pi, -math.pi / 4, 1e5]])
    for x in xs:
        s, c = _lanes._sincos(x)
        assert abs(s - math.sin(x)) <= 2.3e-16 and abs(c - math.cos(x)) <= 2.3e-16, x
    for bad in (math.nan, math.inf, -math.inf):
        assert all(math.isnan(v) for v in _lanes._sincos(bad))


def _both(controllers, scenario, rig, every=10):
    """The same runs through advance_batch (one design per core, the C library's sin) and the lanes."""
    _, _, n, _, k_tap, (phys, rv, fv, A, B) = _run_setup(scenario, None, rig, rig.sample_rate_hz / every)
    N = len(controllers)
    CTRL = np.stack([c.vector() for c in controllers])
    assert _lanes.lanes_fit(CTRL, rv)
    runs = []
    for lanes in (False, True):
        X = np.tile(scenario.start_state(), (N, 1))
        CS, ST = np.zeros((N, kn.N_CS)), np.tile(_fresh_stats(), (N, 1))
        for d, c in enumerate(controllers):
            if isinstance(c, IntegralTracker):
                CS[d, 4] = c.integral_start(float(X[d, 0]))
        OUT = np.zeros((N, (n + every - 1) // every, kn.N_OUT))
        if lanes:
            run_lanes(n, X, CS, ST, CTRL, (phys, rv, fv), k_tap, scenario.tap_alpha_dot_rad_s, every, OUT)
        else:
            kn.advance_batch(n, X, CS, ST, CTRL, phys, rv, fv, A, B, k_tap, scenario.tap_alpha_dot_rad_s, every, OUT)
        runs.append((X, CS, ST, OUT))
    return runs


def _designs(n: int) -> list[Regulator | IntegralTracker]:
    """Regulators and integral laws mixed, from gentle to ones that saturate, chatter and trip."""
    out: list[Regulator | IntegralTracker] = []
    for i, s in enumerate(np.linspace(0.3, 3.0, n)):
        if i % 3 == 2:
            out.append(IntegralTracker(tuple(K8 * s), 0.5 if i % 2 else 0.3))
        else:
            out.append(Regulator(tuple(K5 * s), 0.02 * (i % 4)))
    return out


RIGS = {
    "default": RigConfig(),
    "two substeps, exact encoders": RigConfig(substeps=2, K_EC=0.0, K_EP=0.0),
    "no window: the end stops": RigConfig(window_guard=False),
    "no coasting guard": RigConfig(coast_guard=False),
}


@pytest.mark.parametrize("rig", list(RIGS.values()), ids=list(RIGS))
def test_the_lanes_run_what_the_one_design_kernel_runs(rig):
    # more designs than a block, and not a multiple of one: the last block is short
    designs = [*_designs(2 * LANE_BLOCK + 5), Regulator(tuple(-K5), 0.0), Regulator((1e5, 0.0, 0.0, 0.0), 0.0),
               IntegralTracker(tuple(K7), 0.5), Regulator(tuple(K5), -0.6),
               Regulator(tuple(K5), 0.9)]  # unstable, absurd, chatter, the stops
    scen = Scenario(4.0, tap_alpha_dot_rad_s=1.5708, tap_at_s=0.3, initial_state=(0.1, 0.05, 0.0, 0.0))
    (Xa, CSa, STa, OUTa), (Xb, CSb, STb, OUTb) = _both(designs, scen, rig)
    # the statistics (peaks, counts, first times, trip kinds) exactly; the states to rounding (the polynomial
    # sin and cos differ from the C library's in the last bit now and then)
    assert_allclose(STb, STa, rtol=1e-12, atol=1e-12, equal_nan=True)
    assert_allclose(OUTb, OUTa, rtol=0, atol=1e-9)
    assert_allclose(Xb, Xa, rtol=0, atol=1e-9)
    assert_allclose(CSb[:, [4, 5, 6]], CSa[:, [4, 5, 6]], rtol=1e-12, atol=1e-12)
    kinds, sides = set(STa[:, 7][~np.isnan(STa[:, 4])]), set(STa[:, 6][~np.isnan(STa[:, 5])])
    assert 3.0 in kinds and np.sum(STa[:, 2] > 0) > 10  # an absurd command tripped; many saturated
    if rig.window_guard:
        assert kinds & {1.0, 2.0}  # the window (or the coasting cart's prediction) tripped
    else:
        assert sides == {-1.0, 1.0}  # both end stops hit


def test_the_lanes_cover_the_maps_and_leave_the_rest_to_the_one_design_kernel():
    rv = RigConfig().rig_vector()
    rows = np.stack([Regulator(tuple(K5)).vector(), IntegralTracker(tuple(K8)).vector()])
    assert _lanes.lanes_fit(rows, rv)
    assert not _lanes.lanes_fit(np.stack([Balance(tuple(K5)).vector()]), rv)
    assert not _lanes.lanes_fit(np.stack([ZeroVoltage().vector()]), rv)
    for rig in (RigConfig(noise_x_m=1e-4), RigConfig(plant="linear"), RigConfig(velocity_filter=False)):
        assert not _lanes.lanes_fit(rows, rig.rig_vector())
    held = RigConfig().rig_vector()
    held[12] = 1.0
    assert not _lanes.lanes_fit(rows, held)


def _slow(OUT, ST, part, band):
    return [None] * len(part)


@pytest.mark.parametrize("case", ["tap", "move", "at its target", "nothing moves"])
def test_batch_metrics_are_the_one_run_metrics_and_reasons(case, monkeypatch):
    if case == "tap":
        slow = [place_gains(MODEL, [complex(-w * 0.4, w * 0.92), complex(-w * 0.4, -w * 0.92), -10, -20])
                for w in (0.8, 1.0, 1.2)]  # still swinging after 6 s
        specs = [Regulator(tuple(K5 * s), 0.3) for s in np.linspace(0.2, 3.0, 40)] + [Regulator(tuple(K), 0.3)
                                                                                        for K in slow]
        scen = Scenario(6.0, tap_alpha_dot_rad_s=1.5708, tap_at_s=0.5, initial_state=(0.3, 0.0, 0.0, 0.0))
    elif case == "move":
        slow = [place_gains(MODEL, [complex(-w * 0.4, w * 0.92), complex(-w * 0.4, -w * 0.92), -7, -8, -10],
                            "integral") for w in (0.5, 0.7)]
        specs = [IntegralTracker(tuple(K8 * s), 0.5) for s in np.linspace(0.2, 3.0, 40)] + [
            IntegralTracker(tuple(K), 0.5) for K in slow]
        scen = Scenario(6.0)
    elif case == "at its target":
        specs = [IntegralTracker(tuple(K8), 0.0), IntegralTracker(tuple(K8), 0.4)]
        scen = Scenario(2.0)
    else:
        specs = [Regulator((0.0, 0.0, 0.0, 0.0))] * 2
        scen = Scenario(2.0)
    fast = simulate_batch(specs, scen, output_rate_hz=100.0)
    monkeypatch.setattr(SIM, "batch_metrics", _slow)
    slow = simulate_batch(specs, scen, output_rate_hz=100.0)
    assert len(fast) == len(slow) == len(specs)
    for a, b in zip(fast, slow, strict=True):
        assert a.reasons == b.reasons
        assert list(a.metrics) == list(b.metrics)
        assert_allclose(list(a.metrics.values()), list(b.metrics.values()), rtol=1e-12, atol=1e-15, equal_nan=True)
        assert a.events == b.events and a.feasible == b.feasible
    if case in ("tap", "move"):  # both kinds of run: settled, and still outside the band at the end (NaN)
        key = "alpha_settling_time_s" if case == "tap" else "x_settling_time_s"
        assert any(math.isnan(r.metrics[key]) for r in fast) and any(math.isfinite(r.metrics[key]) for r in fast)


def test_batch_metrics_leave_the_balance_to_the_one_run_path():
    specs = [Balance(tuple(K5))]
    out = np.zeros((1, 10, kn.N_OUT))
    out[0, :, 0] = np.arange(10) * 0.01
    assert batch_metrics(out, np.tile(_fresh_stats(), (1, 1)), specs, 0.05) == [None]


def test_a_batch_is_each_designs_simulate():
    """simulate_batch through the lanes against simulate() (the one-design kernel) of each design."""
    specs = [Regulator(tuple(K5), 0.25), IntegralTracker(tuple(K8), 0.5), IntegralTracker(tuple(K7), 0.5)]
    scen = Scenario(5.0, tap_alpha_dot_rad_s=1.0, tap_at_s=0.5)
    for spec, r in zip(specs, simulate_batch(specs, scen, output_rate_hz=1000.0), strict=True):
        one = simulate(spec, scen)
        assert r.events == one.events
        for k, v in r.metrics.items():
            assert v == pytest.approx(one.metrics[k], rel=1e-9, abs=1e-12, nan_ok=True), k


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")  # Python 3.12+
def test_a_forked_child_runs_its_batches_on_threads_of_its_own():
    """The helper threads are the process's: a child forked after a batch ran starts its own (the parent's
    do not exist in it, and a batch handed to them would wait for ever)."""
    import multiprocessing as mp

    specs = [Regulator(tuple(K5))] * (3 * LANE_BLOCK)
    here = simulate_batch(specs, Scenario(0.5, tap_alpha_dot_rad_s=1.0))
    with mp.get_context("fork").Pool(1) as pool:
        there = pool.apply_async(_peak_voltages, (specs,)).get(timeout=20)
    assert there == [r.metrics["peak_voltage_v"] for r in here]


def _peak_voltages(specs):
    return [r.metrics["peak_voltage_v"] for r in simulate_batch(specs, Scenario(0.5, tap_alpha_dot_rad_s=1.0))]
