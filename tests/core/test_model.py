import numpy as np
import pytest
from numpy.testing import assert_allclose

from gantry_core import DimensionError, GantryParams, LinearModel, dynamics, output_matrices, state_matrices


def numerical_jacobian(p, eps=1e-6):
    A = np.zeros((4, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = eps
        A[:, j] = (dynamics(dx, 0.0, p) - dynamics(-dx, 0.0, p)) / (2 * eps)
    B = (dynamics(np.zeros(4), eps, p) - dynamics(np.zeros(4), -eps, p)) / (2 * eps)
    return A, B.reshape(4, 1)


@pytest.mark.parametrize("p", [GantryParams(), GantryParams.preset("medium", cart_weight=False)], ids=["long", "medium"])
def test_analytic_linearisation_matches_jacobian_of_eq1(p):
    A, B = state_matrices(p)
    An, Bn = numerical_jacobian(p)
    assert_allclose(A, An, rtol=1e-6, atol=1e-8)
    assert_allclose(B, Bn, rtol=1e-6)


def test_dynamics_broadcasts_and_is_nonlinear():
    p = GantryParams()
    states = np.array([[0, 0.5, 0, 0], [0, -0.5, 0, 0]])
    d = dynamics(states, np.array([0.0, 0.0]), p)
    assert d.shape == (2, 4)
    assert_allclose(d[0, 3], -d[1, 3])  # gravity is odd in alpha
    A, _ = state_matrices(p)
    assert abs(d[0, 3] - A[3, 1] * 0.5) > 0.05 * abs(d[0, 3])  # sin(0.5) != 0.5: not the linear model


def test_output_matrices():
    C, D = output_matrices("x_c")
    assert C.tolist() == [[1.0, 0.0, 0.0, 0.0]] and D.shape == (1, 1)
    with pytest.raises(DimensionError, match="output must be one of"):
        output_matrices("theta")  # type: ignore[arg-type]


@pytest.mark.parametrize(("A", "B", "match"), [
    ([[1, 2, 3]], [1], "A must be square"),
    (np.eye(4), [1, 2], "B must be a column of 4"),
    ([[np.nan]], [1], "finite"),
    ("abc", [1], "matrix of numbers"),
], ids=["non-square", "B length", "nan", "text"])
def test_linear_model_rejects_bad_matrices(A, B, match):
    with pytest.raises(DimensionError, match=match):
        LinearModel(A, B)
