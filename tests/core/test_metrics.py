import math

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

from gantry_core import (
    DimensionError,
    response_metrics,
    settling_time_disturbance,
    settling_time_initial_final,
    settling_time_peak_error,
)

T = np.linspace(0, 20, 20001)
SYS = ct.tf([4.0], [1.0, 1.2, 4.0])  # zeta 0.3, omega_n 2


def test_initial_final_matches_python_control_step_info():
    y = ct.step_response(SYS, T).outputs
    info = ct.step_info(SYS, T)
    m = response_metrics(T, y, y_final=1.0)
    assert_allclose(m.settling_time_initial_final_s, info["SettlingTime"], atol=2e-3)
    assert_allclose(m.overshoot_pct, info["Overshoot"], rtol=1e-3)
    assert_allclose(m.peak, info["Peak"], rtol=1e-6)
    assert_allclose(m.peak_time_s, info["PeakTime"], atol=1e-3)
    assert_allclose(m.rise_time_s, info["RiseTime"], atol=2e-3)


def test_peak_error_band_differs_from_initial_final_band_when_peak_exceeds_the_step():
    y = ct.step_response(SYS, T).outputs
    # the peak error is |0 - 1| = 1 (at t = 0), so both bands agree for a step from 0 to 1 ...
    assert_allclose(settling_time_peak_error(T, y, 1.0).value, settling_time_initial_final(T, y, 1.0).value, atol=1e-9)
    # ... and not for a disturbance that swings well past the final value
    d = np.exp(-0.5 * T) * np.sin(3 * T)
    a = settling_time_peak_error(T, d, 0.0, 0.05).value
    b = settling_time_disturbance(T, d, 0.05).value
    assert_allclose(a, b, atol=1e-9)  # y_final 0 makes the two the same definition
    assert math.isnan(settling_time_initial_final(T, d, 0.0).value)  # and the third has no band at all


def test_disturbance_band_analytic():
    y = np.exp(-T)  # |y| <= 0.05 from t = ln 20
    assert_allclose(settling_time_disturbance(T, y, 0.05).value, math.log(20), atol=1e-3)


@pytest.mark.parametrize(("fn", "args", "reason"), [
    (settling_time_initial_final, (1 - np.exp(-T), 1.0), None),
    (settling_time_initial_final, (np.exp(-T) * np.sin(3 * T), 0.0), "y_final equals the initial value"),
    (settling_time_peak_error, (np.ones_like(T), 1.0), "constant"),
    (settling_time_disturbance, (np.zeros_like(T),), "never leaves"),
    (settling_time_disturbance, (np.sin(T),), "still outside the band"),
], ids=["fine", "zero span", "constant", "zero signal", "never settles"])
def test_degenerate_records_give_nan_with_a_reason(fn, args, reason):
    m = fn(T, *args)
    if reason is None:
        assert m.reason is None and math.isfinite(m.value)
    else:
        assert math.isnan(m.value) and reason in m.reason


def test_too_short_and_mismatched():
    assert "too short" in settling_time_disturbance([0, 1], [1, 0]).reason
    with pytest.raises(DimensionError, match="same length"):
        settling_time_disturbance([0, 1, 2], [1, 0])
    m = response_metrics(T, np.sin(T), y_final=0.0)
    assert math.isnan(m.overshoot_pct) and "no step" in m.reasons["overshoot_pct"]


def test_a_vanishing_step_is_no_step():
    """After a tap the last sample is ~1e-9, not 0: that must not pass for a step to settle against."""
    d = np.exp(-T) * np.sin(5 * T)
    assert abs(d[-1]) < 1e-6 and d[-1] != 0
    m = response_metrics(T, d)
    assert math.isnan(m.settling_time_initial_final_s) and math.isnan(m.overshoot_pct)
    assert math.isfinite(m.settling_time_disturbance_s)
