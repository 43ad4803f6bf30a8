"""The digital twin against python-control and scipy, and the report's hardware lesson."""

import math

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from gantry_core import GantryParams, LinearModel, dynamics, frequency_response, pendulum_frequency, place_gains
from gantry_core.experiment import free_swing, sine_response
from gantry_core.twin import (
    ConstantVoltage,
    DigitalController,
    IntegralTracker,
    Regulator,
    RigConfig,
    Scenario,
    SineVoltage,
    Twin,
    TwinPlantCore,
    ZeroVoltage,
    simulate,
    simulate_batch,
)

MODEL = LinearModel.from_params()
PAIR = [-1.8182 + 1.9067j, -1.8182 - 1.9067j]
K5 = place_gains(MODEL, [*PAIR, -10, -20])
K7 = place_gains(MODEL, [*PAIR, -10, -20, -30], "integral")
K8 = place_gains(MODEL, [-2 + 2j, -2 - 2j, -7 + 3j, -7 - 3j, -10], "integral")
IDEAL = RigConfig(K_EC=0.0, K_EP=0.0, velocity_filter=False)


def test_rk4_plant_matches_scipy_solve_ivp():
    p = GantryParams()
    plant = TwinPlantCore(p, IDEAL)
    plant.x[:] = [0.0, 0.4, 0.1, -0.5]
    x0 = plant.x.copy()
    for _ in range(2000):
        plant.apply(2.0)
    ref = solve_ivp(lambda t, x: dynamics(x, 2.0, p), (0, 2.0), x0, rtol=1e-11, atol=1e-12, method="DOP853")
    assert_allclose(plant.x, ref.y[:, -1], rtol=1e-7, atol=1e-9)


def _peak_rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_regulator_tap_agrees_with_python_control_linear_response():
    t = np.arange(0, 6, 1e-3)
    r = simulate(Regulator(K5), Scenario(6.0, tap_alpha_dot_rad_s=0.05), rig=IDEAL)
    cl = ct.ss(MODEL.A - MODEL.B @ K5[None, :], MODEL.B, np.eye(4), 0)
    ref = ct.initial_response(cl, t, [0, 0, 0, 0.05]).outputs
    assert _peak_rel(r.alpha_rad, ref[1]) < 0.02
    assert _peak_rel(r.x_m, ref[0]) < 0.02


def test_integral_step_agrees_with_python_control_forced_response():
    t = np.arange(0, 8, 1e-3)
    target = 0.01
    r = simulate(IntegralTracker(K8, target), Scenario(8.0), rig=IDEAL)
    Ai = np.zeros((5, 5))
    Ai[:4, :4], Ai[4, 0] = MODEL.A, -1.0
    Bi = np.vstack([MODEL.B, [[0.0]]])
    cl = ct.ss(Ai - Bi @ K8[None, :], [[0], [0], [0], [0], [1]], np.eye(5)[:2], 0)
    ref = ct.forced_response(cl, t, target * np.ones_like(t)).outputs
    assert _peak_rel(r.x_m, ref[0]) < 0.02
    assert _peak_rel(r.alpha_rad, ref[1]) < 0.02


def test_linear_plant_option_uses_eq2():
    t = np.arange(0, 5, 1e-3)
    r = simulate(Regulator(K5), Scenario(5.0, tap_alpha_dot_rad_s=0.5), rig=RigConfig(K_EC=0, K_EP=0, velocity_filter=False,
                                                                                       plant="linear"))
    cl = ct.ss(MODEL.A - MODEL.B @ K5[None, :], MODEL.B, np.eye(4), 0)
    ref = ct.initial_response(cl, t, [0, 0, 0, 0.5]).outputs
    assert _peak_rel(r.alpha_rad, ref[1]) < 0.005  # only the 1 ms zero-order hold differs


def test_energy_conserved_with_motor_off_no_damping_cart_held():
    p = GantryParams().with_overrides(B_p=0.0)
    r = simulate(ZeroVoltage(), Scenario(10.0, alpha0_rad=0.3, hold_cart=True), params=p, rig=IDEAL)
    energy = 0.5 * p.J_p * np.gradient(r.alpha_rad, r.t_s) ** 2 + p.M_p * p.g * p.l_p * (1 - np.cos(r.alpha_rad))
    # the gradient is only an estimate of alphadot; use the exact state instead at the end
    tw = Twin(ZeroVoltage(), p, IDEAL, alpha0_rad=0.3, hold_cart=True)
    e0 = p.M_p * p.g * p.l_p * (1 - math.cos(0.3))
    tw.step(10_000)
    x = tw.plant.x
    e1 = 0.5 * p.J_p * x[3] ** 2 + p.M_p * p.g * p.l_p * (1 - math.cos(x[1]))
    assert abs(e1 - e0) / e0 < 1e-6
    assert np.all(r.x_m == 0.0)
    assert np.ptp(energy[5:-5]) / e0 < 1e-3  # and along the way, to the gradient's accuracy


def test_free_swing_frequency_is_omega_p():
    r = simulate(ZeroVoltage(), Scenario(20.0, alpha0_rad=math.radians(3), hold_cart=True))
    fs = free_swing(r.t_s, r.alpha_meas_rad)
    assert_allclose(fs.omega_p_rad_s, pendulum_frequency(GantryParams()), rtol=0.005)


@pytest.mark.parametrize("omega", [3.0, 7.0], ids=["3 rad/s", "7 rad/s"])
def test_small_sine_drive_matches_bode(omega):
    r = simulate(SineVoltage(1.0, omega), Scenario(60.0))
    fit = sine_response(r.t_s, r.alpha_meas_rad, omega, v=r.v_applied_v, steady_after_s=30.0)
    assert_allclose(fit.gain, frequency_response(MODEL, [omega]).magnitude[0], rtol=0.03)


def test_table7_gains_chatter_and_saturate_table8_gains_work():
    """The report: Table 7's gains were erratic on hardware, Table 8's worked."""
    hot = simulate(IntegralTracker(K7, 0.5), Scenario(8.0))
    assert hot.metrics["voltage_std_last_2s_v"] > 0.5
    assert hot.metrics["peak_voltage_v"] == pytest.approx(10.0)
    assert any(e.kind == "voltage_saturation" for e in hot.events)
    calm = simulate(IntegralTracker(K8, 0.5), Scenario(8.0))
    assert calm.metrics["voltage_std_last_2s_v"] < 0.05
    assert abs(calm.metrics["x_final_m"] - 0.5) < 0.002
    assert_allclose(calm.metrics["alpha_settling_time_s"], 2.19, rtol=0.05)
    assert calm.events == []


def test_sine_10v_at_1rad_s_trips_x_max_and_never_hits_an_end_stop():
    r = simulate(SineVoltage(10.0, 1.0), Scenario(10.0))
    kinds = [e.kind for e in r.events]
    assert "x_limit" in kinds and "end_stop" not in kinds
    trip = next(e.t_s for e in r.events if e.kind == "x_limit")
    after = r.t_s >= trip
    assert np.all(r.v_applied_v[after] == 0.0) and np.any(r.v_applied_v[~after] != 0.0)
    assert r.metrics["max_abs_x_m"] < RigConfig().stops_m[1]


def test_without_the_coast_guard_the_cart_would_hit_the_stop():
    """Why the guard exists: cutting the motor at X_MAX alone lets the cart coast into the stop."""
    r = simulate(SineVoltage(10.0, 1.0), Scenario(10.0), rig=RigConfig(coast_guard=False))
    assert [e.kind for e in r.events] == ["x_limit", "end_stop"]


def test_constant_voltage_end_stop_without_x_max_is_recorded():
    r = simulate(ConstantVoltage(-3.0), Scenario(3.0), rig=RigConfig(x_max_m=5.0, stop_margin_m=0.0, coast_guard=False))
    stop = [e for e in r.events if e.kind == "end_stop"]
    assert stop and stop[0].detail == "left"
    assert r.x_m.min() == pytest.approx(-0.1)


def test_stepping_in_chunks_equals_one_run_and_the_per_sample_loop():
    scenario = Scenario(2.0)
    whole = simulate(IntegralTracker(K8, 0.5), scenario)
    tw = Twin(IntegralTracker(K8, 0.5))
    rows = np.vstack([tw.step(n) for n in (1, 299, 700, 1000)])
    assert_allclose(rows[:, 2], whole.alpha_rad, rtol=0, atol=0)
    # the live session's path: plant alone plus controller alone, one sample at a time
    plant, ctrl = TwinPlantCore(), DigitalController(controller=IntegralTracker(K8, 0.5))
    alphas = []
    for _ in range(2000):
        alphas.append(plant.x[1])
        xm, am = plant.measure()
        _, va = ctrl.step(xm, am, plant.t_s)
        plant.apply(va)
    assert_allclose(alphas, whole.alpha_rad, rtol=0, atol=1e-15)


def test_controller_change_between_steps():
    tw = Twin(ZeroVoltage())
    tw.step(500)
    tw.tap(1.0)
    tw.set_controller(Regulator(K5))
    rows = tw.step(5000)
    assert abs(rows[-1, 2]) < math.radians(0.5)
    assert np.any(rows[:100, 6] != 0.0)


def test_noise_is_seeded_and_has_the_configured_spread():
    rig = RigConfig(noise_alpha_rad=0.001, K_EP=0.0, seed=3)
    a = simulate(ZeroVoltage(), Scenario(5.0, hold_cart=True), rig=rig)
    b = simulate(ZeroVoltage(), Scenario(5.0, hold_cart=True), rig=rig)
    assert_allclose(a.alpha_meas_rad, b.alpha_meas_rad, rtol=0, atol=0)
    noise = a.alpha_meas_rad - a.alpha_rad
    assert_allclose(np.std(noise), 0.001, rtol=0.05)
    assert abs(np.mean(noise)) < 1e-4


def test_batch_agrees_with_single_runs():
    designs = [IntegralTracker(K8, 0.5), IntegralTracker(K7, 0.5), Regulator(K5)]
    batch = simulate_batch(designs, Scenario(8.0), output_rate_hz=1000.0)
    for design, res in zip(designs, batch, strict=True):
        single = simulate(design, Scenario(8.0))
        assert_allclose(res.metrics["alpha_settling_time_s"], single.metrics["alpha_settling_time_s"], rtol=1e-12)
        assert res.feasible == (single.events == [])
    assert [r.feasible for r in batch] == [True, False, True]


@pytest.mark.parametrize("cutoff, damping, dt", [(50.0, 0.9, 0.001), (120.0, 0.7071, 0.002), (3.0, 0.05, 0.01)])
def test_the_velocity_filters_tustin_matrices_are_scipys(cutoff, damping, dt):
    # the twin's own bilinear transform (written so a rig process need not import scipy.signal) against scipy's
    from scipy.signal import cont2discrete

    from gantry_core.twin.config import tustin

    wc, z = cutoff, damping
    A, B = np.array([[0.0, 1.0], [-wc * wc, -2 * z * wc]]), np.array([[0.0], [1.0]])
    C, D = np.array([[0.0, wc * wc]]), np.zeros((1, 1))
    ours = tustin(A, B, C, D, dt)
    theirs = cont2discrete((A, B, C, D), dt, method="bilinear")[:4]
    for o, t in zip(ours, theirs, strict=True):
        assert o.shape == t.shape
        assert_allclose(o, t, rtol=1e-12, atol=1e-12)

