"""The report's numbers (ip02-spg.md), from the default parameters and from the printed A and B."""

import math

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

from gantry_core import (
    GantryParams,
    LinearModel,
    coupled_mode,
    eigenvalues,
    frequency_response,
    pendulum_frequency,
    place_gains,
    poles_from_spec,
    settling_time_peak_error,
    state_matrices,
    transfer_function,
)

A_REPORT = [[0, 0, 1, 0], [0, 0, 0, 1], [0, 1.5216, -11.6513, 0.0049], [0, -26.1093, 26.8458, -0.0841]]
B_REPORT = [0, 0, 1.5304, -3.5261]
MODELS = {"params": LinearModel.from_params(), "printed": LinearModel(A_REPORT, B_REPORT)}
PAIR = ["-1.8182+1.9067j", "-1.8182-1.9067j"]


def assert_gains(K, expected):
    """Within 0.5 %, or 0.05 absolute for the small entries."""
    K, expected = np.asarray(K), np.asarray(expected)
    tol = np.maximum(0.005 * np.abs(expected), 0.05)
    assert np.all(np.abs(K - expected) <= tol), f"{K} vs {expected}"


def test_linearisation_reproduces_eq7_to_four_significant_digits():
    A, B = state_matrices(GantryParams())
    assert_allclose(A, A_REPORT, rtol=5e-4, atol=1e-12)
    assert_allclose(B.ravel(), B_REPORT, rtol=5e-4)


def test_omega_p_eq11():
    assert_allclose(pendulum_frequency(GantryParams()), 4.7543, rtol=2e-4)


@pytest.mark.parametrize("model", MODELS.values(), ids=MODELS.keys())
class TestReportTables:
    def test_eigenvalues(self, model):
        ev = eigenvalues(model)
        assert_allclose(ev.real, [-11.40, -0.17, -0.17, 0.0], atol=0.005)
        assert_allclose(ev.imag, [0, -4.80, 4.80, 0], atol=0.005)

    def test_coupled_natural_frequency_and_damping_table2(self, model):
        wn, zeta = coupled_mode(model)
        assert_allclose(wn, 4.8065, rtol=5e-4)
        assert_allclose(zeta, 0.0352, rtol=5e-3)

    def test_transfer_function_eq9(self, model):
        G = transfer_function(model)
        # the printed A, B are rounded to 4 digits, which leaves 1e-3 of the cancelled zero at s = 0
        assert_allclose(G.num[0][0], [-3.526, 0.0], rtol=1e-3, atol=2e-3)
        assert_allclose(G.den[0][0], [1.0, 11.74, 26.96, 263.4], rtol=1e-3)

    @pytest.mark.parametrize(("omega", "mag", "db"), [(3.0, 0.064, -23.95), (4.8065, 0.842, -1.49), (7.0, 0.071, -22.98)],
                             ids=["3 rad/s", "omega_n", "7 rad/s"])
    def test_bode_magnitude_table4(self, model, omega, mag, db):
        fr = frequency_response(model, [omega])
        assert_allclose(fr.magnitude[0], mag, rtol=0.01)
        assert_allclose(fr.magnitude_db[0], db, atol=0.03)

    def test_regulator_gains_table5(self, model):
        assert_gains(place_gains(model, [*PAIR, -10, -20]), [40.13, -63.95, 19.30, 2.16])

    def test_integral_gains_table7(self, model):
        assert_gains(place_gains(model, [*PAIR, -10, -20, -30], "integral"), [847.6, 7.2, 237.5, 88.4, -1204.0])

    def test_integral_gains_table8(self, model):
        K = place_gains(model, ["-2+2j", "-2-2j", "-7+3j", "-7-3j", -10], "integral")
        assert_gains(K, [112.4, -28.2, 31.3, 9.0, -134.1])


def test_poles_from_spec():
    spec = poles_from_spec(5, 2.2, [-10, -20])
    assert_allclose([spec.zeta, spec.omega_n_rad_s], [0.6901, 2.6346], rtol=2e-4)
    assert_allclose(spec.poles[:2], [-1.8182 + 1.9067j, -1.8182 - 1.9067j], atol=1e-4)
    assert_allclose(spec.poles[2:], [-10, -20])


def test_tap_settling_time_table5_with_the_reports_stepinfo_call():
    """Linear continuous closed loop (as Simulink), alphadot(0) = pi/2, stepinfo(y_final 0.5 deg, 5 %)."""
    model = MODELS["params"]
    K = place_gains(model, [*PAIR, -10, -20])
    cl = ct.ss(model.A - model.B @ K[None, :], model.B, np.eye(4), 0)
    t = np.linspace(0, 10, 20001)
    alpha_deg = np.degrees(ct.initial_response(cl, t, [0, 0, 0, math.pi / 2]).outputs[1])
    ts = settling_time_peak_error(np.r_[0, t], np.r_[0, alpha_deg], y_final=0.5, band=0.05)
    assert_allclose(ts.value, 2.4819, rtol=0.02)
