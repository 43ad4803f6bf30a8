"""The other labs' maps: each cell is the twin's own run of that design (checked against simulate and
simulate_move called apart), the feasibility rules say why, and auto-tune's answer is the map's best."""

import math

import numpy as np
import pytest

from gantry_core import LinearModel
from gantry_core.lab_maps import balance_map, best, cart_gains_at, crane_map
from gantry_core.shaping import design_shaper
from gantry_core.sip import balance_gains, sip_params, sip_rig
from gantry_core.twin import Balance, Scenario, simulate
from gantry_core.twin.moves import crane_mode, simulate_move


def test_a_crane_cell_is_the_move_simulated_apart_and_auto_tune_is_the_fastest_within_the_limits():
    kps = [15.0, 30.0, 60.0]
    cells = crane_map(["none", "zv", "zvd"], kps)
    assert len(cells) == 9
    zv30 = next(c for c in cells if c.inputs["shaper"] == "zv" and c.inputs["kp"] == 30.0)
    move = simulate_move(0.5, design_shaper("zv", *crane_mode(LinearModel.from_params(), (30.0, 8.0))), (30.0, 8.0))
    assert zv30.metrics["residual_sway_deg"] == pytest.approx(math.degrees(move.residual_sway_rad), rel=1e-12)
    assert zv30.metrics["move_time_s"] == pytest.approx(move.move_time_s) and zv30.feasible
    for c in cells:
        if c.inputs["shaper"] == "none":  # a step leaves 9-31 deg of sway: never within 1 deg
            assert not c.feasible and ("sway" in c.broken or "V" in c.broken)
        if c.metrics["peak_voltage_v"] > 9.0:
            assert not c.feasible and "peak |V|" in c.broken
    tuned = best(cells, "move_time_s")
    ok = [c for c in cells if c.feasible]
    assert tuned is not None and tuned.metrics["move_time_s"] == min(c.metrics["move_time_s"] for c in ok)
    assert tuned.inputs["shaper"] == "zv" and tuned.metrics["residual_sway_deg"] <= 1.0
    assert cart_gains_at(60.0)[1] == pytest.approx(8.0 * math.sqrt(2.0))


def test_a_balance_cell_is_the_tap_simulated_apart_and_auto_tune_settles_sooner_than_the_courseware():
    P, RIG = sip_params(), sip_rig()
    cells = balance_map([*np.geomspace(30, 1000, 5).tolist(), 350.0], [0.005, 0.02, 0.08, 2.0], P, RIG)
    course = next(c for c in cells if c.inputs == {"q_alpha": 350.0, "R": 0.02})
    assert pytest.approx(list(balance_gains(P)), rel=1e-12) == course.K
    alone = simulate(Balance(tuple(course.K)), Scenario(8.0, initial_state=(0.0, math.pi, 0.0, 0.0),
                                                        tap_alpha_dot_rad_s=math.pi / 2, tap_at_s=1.0), P, RIG,
                     output_rate_hz=200.0)  # as the batch keeps its series
    assert course.metrics["peak_alpha_deg"] == pytest.approx(math.degrees(alone.metrics["peak_alpha_rad"]), rel=1e-12)
    assert course.metrics["max_travel_m"] == pytest.approx(alone.metrics["max_abs_x_m"], rel=1e-12)
    assert course.metrics["alpha_settling_time_s"] == pytest.approx(alone.metrics["alpha_settling_time_s"] - 1.0)
    assert course.feasible and course.metrics["peak_alpha_deg"] == pytest.approx(10.9, abs=0.1)
    for c in cells:
        if c.feasible:  # the margins: 15 of the fall's 20 deg, 2 cm inside the window, no chatter
            assert c.metrics["peak_alpha_deg"] <= 15.0 and c.metrics["max_travel_m"] <= 0.337
            assert c.metrics["chatter_v"] <= 0.5
        else:
            assert c.broken
    tuned = best(cells, "alpha_settling_time_s")
    assert tuned is not None and tuned.metrics["alpha_settling_time_s"] <= course.metrics["alpha_settling_time_s"]
    assert any("trips" in c.broken for c in cells)  # the map reaches designs that lose the pendulum or the window
