import numpy as np
import pytest
from numpy.testing import assert_allclose

from gantry_core import (
    DimensionError,
    InvalidPolesError,
    LinearModel,
    NotControllableError,
    closed_loop_poles,
    lqr_gains,
    parse_pole,
    place_gains,
    poles_from_spec,
    validate_poles,
)

MODEL = LinearModel.from_params()


@pytest.mark.parametrize(("text", "value"), [("-1.82+1.91j", -1.82 + 1.91j), ("-1.82 - 1.91i", -1.82 - 1.91j),
                                             ("-10", -10), ([-2, 3], -2 + 3j), (-7.5, -7.5), ("-1e1", -10)],
                         ids=["j", "i with spaces", "real text", "pair", "float", "exponent"])
def test_parse_pole(text, value):
    assert parse_pole(text) == value


@pytest.mark.parametrize(("poles", "n", "match"), [
    (["abc", -1, -2, -3], 4, "'abc' is not a complex number"),
    ([-1, -2, -3], 4, "expected 4 poles"),
    (["-1+2j", -1, -2, -3], 4, "-1\\+2j has no partner -1-2j"),
    ([1, -1, -2, -3], 4, "right half-plane"),
    (["2j", "-2j", -2, -3], 4, "imaginary axis"),
    ([float("nan"), -1, -2, -3], 4, "finite"),
    ([True, -1, -2, -3], 4, "must be a number"),
], ids=["text", "count", "unpaired", "rhp", "axis", "nan", "bool"])
def test_invalid_poles(poles, n, match):
    with pytest.raises(InvalidPolesError, match=match):
        validate_poles(poles, n)


@pytest.mark.parametrize(("poles", "controller"), [
    ([-2, -2, -3, -3], "regulator"),
    ([-3, -3, -3, -3], "regulator"),
    ([-2, -2, -2, -5, -5], "integral"),
    ([-1 + 1j, -1 - 1j, -1 + 1j, -1 - 1j], "regulator"),
], ids=["two pairs", "quadruple", "integral repeated", "repeated complex"])
def test_repeated_poles_are_placed(poles, controller):
    K = place_gains(MODEL, poles, controller)
    cl = closed_loop_poles(MODEL, K, controller)
    # repeated eigenvalues of A - BK are sensitive: compare characteristic polynomials
    assert_allclose(np.poly(cl).real, np.poly(poles).real, rtol=1e-6)


def test_place_matches_closed_loop_poles():
    poles = [-1.5 + 1j, -1.5 - 1j, -6, -9]
    K = place_gains(MODEL, poles)
    assert_allclose(np.sort_complex(closed_loop_poles(MODEL, K)), np.sort_complex(poles), atol=1e-8)


def test_uncontrollable_model_is_an_error():
    A = np.diag([-1.0, -2.0, -3.0, -4.0])
    B = np.array([1.0, 1.0, 0.0, 1.0])  # the third mode is untouched by the input
    with pytest.raises(NotControllableError, match="rank 3 of 4"):
        place_gains(LinearModel(A, B), [-1, -2, -3, -4])


@pytest.mark.parametrize("controller", ["regulator", "integral"])
def test_lqr_stabilises_both_controllers(controller):
    n = 4 if controller == "regulator" else 5
    K = lqr_gains(MODEL, np.eye(n), 1.0, controller)
    assert K.shape == (n,)
    assert np.all(closed_loop_poles(MODEL, K, controller).real < 0)


@pytest.mark.parametrize(("Q", "R", "match"), [
    (np.eye(3), 1, "Q must be 4x4"), (np.eye(4), [[1, 0]], "R must be 1x1"), (-np.eye(4), 1, "positive semi-definite"),
    (np.eye(4), 0, "R must be > 0"), ([[1, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], 1, "symmetric"),
], ids=["Q shape", "R shape", "Q negative", "R zero", "Q asymmetric"])
def test_lqr_rejects_bad_weights(Q, R, match):
    with pytest.raises(DimensionError, match=match):
        lqr_gains(MODEL, Q, R)


def test_closed_loop_poles_checks_K_length():
    with pytest.raises(DimensionError, match="K must have 5 entries for the integral"):
        closed_loop_poles(MODEL, [1, 2, 3, 4], "integral")


@pytest.mark.parametrize(("os_pct", "ts"), [(0, 2.2), (100, 2.2), (5, 0), (5, -1)])
def test_spec_out_of_range(os_pct, ts):
    with pytest.raises(InvalidPolesError):
        poles_from_spec(os_pct, ts)


def test_lqr_ragged_q_is_a_dimension_error():
    from gantry_core import LinearModel, lqr_gains
    from gantry_core.errors import DimensionError

    with pytest.raises(DimensionError, match="rows of equal length"):
        lqr_gains(LinearModel.from_params(), [[1.0, 0.0], [1.0]], 1.0)
