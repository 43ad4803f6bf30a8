"""The inverted pendulum (SIP): the model about upright against a finite-difference Jacobian of eq. (1), the
courseware's LQR against python-control on that Jacobian, and the balance law on the nonlinear twin: engaged
only near upright, held within 2 degrees, a pi/2 rad/s tap recovered within the track's window, a fall tripped."""

import math

import control as ct
import numpy as np
import pytest

from gantry_core import DimensionError, ParameterError, dynamics
from gantry_core.sip import (
    ENGAGE_DEG,
    FALL_DEG,
    LQR_Q,
    LQR_R,
    balance_gains,
    from_upright,
    sip_params,
    sip_rig,
    upright_matrices,
    upright_model,
)
from gantry_core.twin import Balance, DigitalController, Scenario, TwinPlantCore, simulate

P, RIG = sip_params(), sip_rig()
K = tuple(balance_gains())


def jacobian_at_upright() -> tuple[np.ndarray, np.ndarray]:
    """A and B by central differences of report eq. (1) at alpha = pi: independent of upright_matrices."""
    x0, h = np.array([0.0, math.pi, 0.0, 0.0]), 1e-6
    A = np.column_stack([(dynamics(x0 + h * e, 0.0, P) - dynamics(x0 - h * e, 0.0, P)) / (2 * h) for e in np.eye(4)])
    B = (dynamics(x0, h, P) - dynamics(x0, -h, P)) / (2 * h)
    return A, B.reshape(4, 1)


def alpha_up_deg(r) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.degrees(np.mod(r.alpha_rad, 2 * np.pi) - np.pi)


def balanced(alpha0_deg: float = 0.0, tap: float = 0.0, seconds: float = 10.0):  # type: ignore[no-untyped-def]
    return simulate(Balance(K), Scenario(seconds, initial_state=(0.0, math.pi + math.radians(alpha0_deg), 0.0, 0.0),
                                         tap_alpha_dot_rad_s=tap, tap_at_s=1.0), P, RIG)


def test_the_model_about_upright_is_the_jacobian_of_eq_1_there_and_unstable():
    A, B = upright_matrices(P)
    Aj, Bj = jacobian_at_upright()
    np.testing.assert_allclose(A, Aj, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(B, Bj, rtol=1e-9, atol=1e-12)
    ev = np.linalg.eigvals(A)
    assert ev.real.max() == pytest.approx(4.843, abs=0.005)  # the pendulum falls: one pole in the right half-plane
    # about upright gravity pulls the other way than about hanging down (eq. 2's A[3,1] is -26.1 with the weight)
    assert A[3, 1] > 0 and upright_model(P).n_states == 4


def test_the_courseware_lqr_is_python_controls_on_the_jacobian_and_stabilises():
    assert (LQR_Q, LQR_R, ENGAGE_DEG, FALL_DEG) == ((35.0, 350.0, 0.1, 0.1), 0.02, 10.0, 20.0)  # setup_ip02_sip.m
    Aj, Bj = jacobian_at_upright()
    Kct, _, _ = ct.lqr(Aj, Bj, np.diag(LQR_Q), LQR_R)
    np.testing.assert_allclose(K, np.asarray(Kct).ravel(), rtol=1e-5)
    assert np.linalg.eigvals(Aj - Bj @ np.asarray(K)[None, :]).real.max() < -1.0
    assert pytest.approx((-41.83, 182.72, -46.56, 25.96), abs=0.01) == K


@pytest.mark.parametrize("alpha", [math.pi + 0.1, math.pi - 0.1, 3 * math.pi + 0.1, -math.pi + 0.1, 0.0])
def test_the_angle_from_upright_wraps(alpha):
    up = from_upright(alpha)
    assert -math.pi <= up < math.pi and math.isclose(math.cos(up), -math.cos(alpha), abs_tol=1e-12)
    assert math.isclose(math.sin(up), -math.sin(alpha), abs_tol=1e-12)


@pytest.mark.parametrize("alpha0", [5.0, -5.0])
def test_started_5_degrees_from_upright_the_balance_holds_within_2_degrees(alpha0):
    r = balanced(alpha0, seconds=11.0)
    up = alpha_up_deg(r)
    after = r.t_s >= 1.0  # the catch: from 5 deg to under 1 deg within a second, at the voltage limit for ~40 ms
    assert np.abs(up[after]).max() < 2.0 and np.abs(up[r.t_s >= 0.5]).max() < 1.0
    assert [e.kind for e in r.events] == ["voltage_saturation"] and r.metrics["saturated_samples"] < 100
    lo, hi = RIG.window_m
    assert lo < r.x_m.min() and r.x_m.max() < hi and abs(r.x_m[-1]) < 0.01  # back where it engaged


@pytest.mark.parametrize("tap", [math.pi / 2, -math.pi / 2])
def test_a_pi_over_2_tap_is_recovered_within_the_tracks_window(tap):
    r = balanced(0.0, tap, seconds=8.0)
    up = alpha_up_deg(r)
    assert [e.kind for e in r.events] == ["voltage_saturation"], r.events  # no window, no stop, no fall
    assert 8.0 < np.abs(up).max() < 14.0  # measured 10.9 deg
    travel = np.abs(r.x_m).max()
    assert 0.30 < travel < RIG.window_m[1]  # 0.321 m of the 0.357 m (the courseware's X_MAX 0.3 m would not do)
    assert np.abs(up[r.t_s >= 5.0]).max() < 1.0 and r.metrics["alpha_settling_time_s"] < 4.0


def test_the_balance_does_not_engage_beyond_its_window_and_trips_on_a_fall():
    far = balanced(25.0, seconds=2.0)
    assert far.metrics["peak_voltage_v"] == 0.0 and not far.events  # never engaged: not a volt
    fell = balanced(0.0, tap=4.0, seconds=4.0)  # no voltage recovers this
    kinds = [e.kind for e in fell.events]
    assert ("fall" in kinds or "x_limit" in kinds) and "end_stop" not in kinds[: kinds.index(
        "fall" if "fall" in kinds else "x_limit") + 1]
    c = DigitalController(RIG, Balance(K), P)
    plant = TwinPlantCore(P, RIG)
    plant.hold_up(math.pi + math.radians(15.0))  # held by hand, 15 deg off: the motor stays at 0 V
    for _ in range(100):
        assert c.step(*plant.measure(), plant.t_s) == (0.0, 0.0)
        plant.apply(0.0)
    assert not c.engaged and plant.x[1] == pytest.approx(math.pi + math.radians(15.0))  # held still
    plant.hold_up(math.pi + math.radians(3.0))
    c.step(*plant.measure(), plant.t_s)
    assert c.engaged
    plant.hold_up(math.pi + math.radians(21.0))
    c.step(*plant.measure(), plant.t_s)
    assert c.tripped and c.trip_kind == "fall"


def test_a_balance_with_a_bad_window_is_a_parameter_error():
    with pytest.raises(ParameterError, match="engage_deg < fall_deg"):
        Balance(K, engage_deg=25.0, fall_deg=20.0)
    with pytest.raises(DimensionError, match="4 entries"):
        Balance((1.0, 2.0, 3.0))
