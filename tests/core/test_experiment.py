import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from gantry_core import (
    AnalysisError,
    GantryParams,
    LinearModel,
    free_swing,
    frequency_response,
    pendulum_frequency,
    sine_response,
)

K_EP = 2 * math.pi / 4096
RNG = np.random.default_rng(7)


def encoder(alpha, noise_rad=0.0005):
    """Noise, then quantisation to the pendulum encoder's 0.088 deg."""
    return np.round((alpha + RNG.normal(0, noise_rad, alpha.shape)) / K_EP) * K_EP


@pytest.mark.parametrize("rate_hz", [100, 500, 1000], ids=["100 Hz", "500 Hz", "1 kHz"])
def test_free_swing_recovers_omega_p_and_damping(rate_hz):
    wp, zeta = pendulum_frequency(GantryParams()), 0.004
    t = np.arange(0, 30, 1 / rate_hz)
    wd = wp * math.sqrt(1 - zeta**2)
    alpha = encoder(math.radians(15) * np.exp(-zeta * wp * t) * np.cos(wd * t))
    fs = free_swing(t, alpha)
    assert_allclose(fs.omega_p_rad_s, wd, rtol=0.005)
    assert_allclose(fs.damping_ratio, zeta, rtol=0.15)


def test_free_swing_needs_a_swing():
    with pytest.raises(AnalysisError, match="no swing"):
        free_swing(np.arange(0, 5, 1e-3), np.zeros(5000))
    with pytest.raises(AnalysisError, match="need at least 3"):
        free_swing(np.arange(0, 1.5, 1e-3), np.cos(4.75 * np.arange(0, 1.5, 1e-3)))


@pytest.mark.parametrize("omega", [3.0, 4.8, 7.0], ids=["3 rad/s", "omega_n", "7 rad/s"])
def test_sine_fit_recovers_gain_and_phase(omega):
    fr = frequency_response(LinearModel.from_params(), [omega])
    gain, phase = fr.magnitude[0], math.radians(fr.phase_deg[0])
    t = np.arange(0, 40, 1e-3)
    v = 3.0 * np.sin(omega * t)
    alpha = encoder(3.0 * gain * np.sin(omega * t + phase) + 0.01)
    by_amp = sine_response(t, alpha, omega, amplitude_v=3.0, steady_after_s=10)
    by_v = sine_response(t, alpha, omega, v=v, steady_after_s=10)
    for fit in (by_amp, by_v):
        assert_allclose(fit.gain, gain, rtol=0.03)
        assert_allclose(fit.gain_db, 20 * math.log10(gain), atol=0.26)
        assert_allclose(math.radians(fit.phase_deg), math.atan2(math.sin(phase), math.cos(phase)), atol=0.03)
        assert_allclose(fit.offset, 0.01, atol=1e-3)


def test_sine_fit_errors():
    t = np.arange(0, 2, 1e-3)
    with pytest.raises(AnalysisError, match="exactly one"):
        sine_response(t, np.sin(t), 1.0)
    with pytest.raises(AnalysisError, match="less than one period"):
        sine_response(t, np.sin(t), 1.0, amplitude_v=1.0)
