"""The design explorer: batch gains against python-control, the map's verdicts on the report's designs,
auto-tune's designs confirmed by an independent twin run."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from gantry_core import LinearModel, ParameterError, place_gains
from gantry_core.design import design_matrices
from gantry_core.explore import (
    REPORT_DESIGNS,
    Constraints,
    Design,
    GridAxis,
    autotune,
    batch_gains,
    design_of,
    evaluate,
    grid_designs,
    locate,
    scenario,
)
from gantry_core.twin import IntegralTracker, Regulator, RigConfig, simulate

MODEL = LinearModel.from_params()
K5_ALPHA_SETTLING_S = 1.936  # Table 5's design after the lab's tap, on the twin (measured on the twin rig: 1.918 s)


@pytest.mark.parametrize("controller", ["regulator", "integral"])
def test_batch_gains_match_python_control_place(controller):
    rng = np.random.default_rng(7)
    n = 4 if controller == "regulator" else 5
    sets = []
    for _ in range(40):
        re, im = -rng.uniform(0.5, 6.0), rng.uniform(0.1, 6.0)
        sets.append([complex(re, im), complex(re, -im), *(-rng.uniform(1.0, 40.0, n - 2))])
    K = batch_gains(MODEL, sets, controller)
    A, B = design_matrices(MODEL, controller)
    for ps, k in zip(sets, K, strict=True):
        ref = np.asarray(ct.place(A, B, ps)).ravel()
        np.testing.assert_allclose(k, ref, rtol=1e-6, atol=1e-8 * np.abs(ref).max())


def test_batch_gains_take_repeated_poles_like_ackermann():
    ps = [-2.0, -2.0, -5.0, -5.0]  # zeta = 1: python-control's place refuses it
    A, B = design_matrices(MODEL, "regulator")
    np.testing.assert_allclose(batch_gains(MODEL, [ps], "regulator")[0], np.asarray(ct.acker(A, B, ps)).ravel(),
                               rtol=1e-9)


def test_a_design_is_its_poles_and_back():
    for controller, poles in REPORT_DESIGNS.values():
        d = design_of(poles)
        np.testing.assert_allclose(sorted(d.poles(), key=lambda p: (p.real, p.imag)),
                                   sorted(poles, key=lambda p: (complex(p).real, complex(p).imag)), atol=1e-9)
        np.testing.assert_allclose(batch_gains(MODEL, [d.poles()], controller)[0],
                                   place_gains(MODEL, poles, controller), rtol=1e-6)
    d5 = design_of(REPORT_DESIGNS["table 5"][1])
    assert (d5.zeta, d5.omega_n_rad_s) == pytest.approx((0.6901, 2.6346), abs=1e-4)  # the report's spec
    # Table 7's extras (-10, -20, -30) against Table 8's (-7 +/- 3j, -10): geometric means 18.17 and 8.34
    assert design_of(REPORT_DESIGNS["table 7"][1], design_of(REPORT_DESIGNS["table 8"][1]).extra_poles
                     ).extra_scale == pytest.approx(18.171 / 8.340, rel=1e-3)


def test_evaluate_is_the_twin_run_of_the_labs_scenario():
    """The batch verdict of Table 5's design against one independent simulate() of the same tap."""
    d = design_of(REPORT_DESIGNS["table 5"][1])
    (e,) = evaluate([d], "regulator")
    scen, mid = scenario("regulator", RigConfig())
    r = simulate(Regulator(e.K, mid), scen)
    assert e.metrics["alpha_settling_time_s"] == pytest.approx(r.metrics["alpha_settling_time_s"] - 0.5, abs=0.011)
    assert e.metrics["alpha_settling_time_s"] == pytest.approx(K5_ALPHA_SETTLING_S, abs=0.02)
    assert e.metrics["peak_voltage_v"] == pytest.approx(r.metrics["peak_voltage_v"], rel=1e-9)
    assert e.metrics["peak_alpha_deg"] == pytest.approx(10.79, abs=0.1)  # Table 5's tap, as the run measured
    assert e.feasible and r.events == []


def test_the_map_marks_table_7_infeasible_and_table_8_feasible():
    """An integral map over omega_n and the extra poles' speed, on Table 8's pattern (the one that worked)."""
    base = design_of(REPORT_DESIGNS["table 8"][1])
    x, y = GridAxis("omega_n_rad_s", 1.5, 4.0, 11), GridAxis("extra_scale", 0.4, 2.4, 11)
    cells = evaluate(grid_designs(base, x, y), "integral")
    assert len(cells) == 121
    t7 = design_of(REPORT_DESIGNS["table 7"][1], base.extra_poles)
    c7, r7 = locate(t7, x, y)
    c8, r8 = locate(base, x, y)
    cell7, cell8 = cells[r7 * x.count + c7], cells[r8 * x.count + c8]
    assert set(cell7.broken) & {"voltage", "chatter"}, cell7.metrics
    assert cell8.feasible, cell8.broken
    # the designs themselves, exactly: Table 7 touches 10 V and chatters (~1 V rms at rest), Table 8 does neither
    e7, e8 = evaluate([design_of(REPORT_DESIGNS["table 7"][1])], "integral") + \
        evaluate([base], "integral")
    assert e7.metrics["peak_voltage_v"] == pytest.approx(10.0, abs=0.01) and e7.metrics["chatter_v"] > 0.8
    assert {"voltage", "chatter"} <= set(e7.broken)
    assert e8.feasible and e8.metrics["chatter_v"] < 0.05 and e8.metrics["peak_voltage_v"] < 4.0
    # slow extras are the feasible corner, fast ones chatter: the map is not all one colour
    assert cells[0].feasible and not cells[-1].feasible


def test_the_map_has_a_cap_and_sane_axes():
    base = design_of(REPORT_DESIGNS["table 5"][1])
    with pytest.raises(ParameterError, match="cap of 2500"):
        grid_designs(base, GridAxis("zeta", 0.3, 1.0, 51), GridAxis("omega_n_rad_s", 1, 8, 50))
    with pytest.raises(ParameterError, match="different parameters"):
        grid_designs(base, GridAxis("zeta", 0.3, 1.0, 5), GridAxis("zeta", 0.3, 1.0, 5))
    with pytest.raises(ParameterError, match="zeta's axis"):
        GridAxis("zeta", 0.3, 1.5, 5)
    with pytest.raises(ParameterError, match="extra poles"):
        evaluate([Design(0.7, 2.0, (-10,))], "regulator")


def test_autotune_beats_table_5_within_the_limits():
    base = design_of(REPORT_DESIGNS["table 5"][1])
    r = autotune("regulator", base)
    assert r.best is not None and r.runs > 500
    assert r.best.metrics["settling_time_s"] <= K5_ALPHA_SETTLING_S
    assert r.limited_by in ("voltage", "travel", "chatter")
    # confirmed by an independent run: no event, the voltage inside the margin, settled as fast
    scen, mid = scenario("regulator", RigConfig())
    check = simulate(Regulator(place_gains(MODEL, r.best.design.poles(), "regulator"), mid), scen)
    assert check.events == [] and check.metrics["peak_voltage_v"] <= 9.0
    assert check.metrics["voltage_std_last_2s_v"] <= 0.5
    assert check.metrics["alpha_settling_time_s"] - 0.5 == pytest.approx(r.best.metrics["settling_time_s"], abs=0.011)


def test_autotune_moves_half_a_metre_with_little_overshoot():
    base = design_of(REPORT_DESIGNS["table 8"][1])
    cons = Constraints(overshoot_pct=5.0)
    r = autotune("integral", base, cons=cons)
    assert r.best is not None
    check = simulate(IntegralTracker(place_gains(MODEL, r.best.design.poles(), "integral"), 0.5),
                     scenario("integral", RigConfig())[0])
    assert check.events == []
    assert check.metrics["x_overshoot_pct"] < 5.0 and check.metrics["x_final_m"] == pytest.approx(0.5, abs=0.01)
    assert check.metrics["voltage_std_last_2s_v"] <= 0.5 and check.metrics["peak_voltage_v"] <= 9.0
    t8 = evaluate([base], "integral")[0].metrics["settling_time_s"]
    assert r.best.metrics["settling_time_s"] < t8  # faster than the design that worked on the rig
    assert not math.isnan(r.best.metrics["settling_time_s"])
