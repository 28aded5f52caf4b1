"""The one multi-start least squares and Jacobian covariance every fit uses."""

import numpy as np
import pytest

from sysid.identification.least_squares import (
    best_of_starts,
    central_jacobian,
    standard_errors,
)


def test_best_of_starts_keeps_the_lowest_cost_and_skips_failing_starts():
    # (x^2 - 1)^2 has minima at x = +-1 and a local maximum at 0; a start at 0 stays there.
    def resid(theta):
        if theta[0] > 10:
            raise ValueError("outside the model")  # a start the solver cannot use
        return np.array([theta[0] ** 2 - 1.0, 0.1 * (theta[0] - 1.0)])

    best = best_of_starts(resid, [[0.0], [20.0], [-2.0], [2.0]])
    np.testing.assert_allclose(best.x, [1.0], atol=1e-6)  # the tilt 0.1 (x - 1) makes +1 the lower cost
    assert best_of_starts(resid, [[20.0]]) is None


def test_standard_errors_are_those_of_linear_regression(rng):
    # For a linear model the Gauss-Newton covariance is exact: s^2 (X^T X)^-1 with
    # s^2 = |r|^2/(m - n) (any regression textbook, e.g. Draper & Smith, Applied Regression
    # Analysis, Sec. 2.6).
    x = np.linspace(0.0, 1.0, 50)
    X = np.column_stack([np.ones_like(x), x])
    y = 2.0 + 3.0 * x + 0.1 * rng.standard_normal(x.size)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ coef
    expected = np.sqrt(np.diag(np.linalg.inv(X.T @ X)) * (r @ r) / (x.size - 2))
    np.testing.assert_allclose(standard_errors(-X, r), expected, rtol=1e-12)  # rounding of pinv only


def test_central_jacobian_of_a_known_function():
    def fun(x):
        return np.array([x[0] ** 2 * x[1], np.sin(x[1])])

    x = np.array([1.5, 0.3])
    exact = np.array([[2 * x[0] * x[1], x[0] ** 2], [0.0, np.cos(x[1])]])
    # Central differences with h = 1e-6: truncation h^2 f''' / 6 ~ 1e-12, rounding eps/h ~ 1e-10.
    np.testing.assert_allclose(central_jacobian(fun, x), exact, atol=1e-9)


@pytest.mark.parametrize("step", [1e-4, 1e-6])
def test_central_jacobian_step_is_the_callers(step):
    assert central_jacobian(lambda x: x**3, np.array([2.0]), step=step)[0, 0] == pytest.approx(12.0, rel=1e-6)
