"""The one multi-start least squares and Jacobian covariance every fit uses."""

import numpy as np
import pytest

from sysid.identification.least_squares import (
    central_jacobian,
    levenberg_marquardt,
    standard_errors,
)

UNBOUNDED = (np.full(2, -np.inf), np.full(2, np.inf))


def _rosenbrock(x):
    return np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])


def _rosenbrock_jacobian(x):
    return np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]])


def test_levenberg_marquardt_finds_rosenbrocks_minimum_from_the_classic_start():
    # Rosenbrock's valley as least squares: the minimum (1, 1), cost 0, from (-1.2, 1) (More,
    # Garbow & Hillstrom, ACM TOMS 7, 1981, problem 1).
    sol = levenberg_marquardt(_rosenbrock, _rosenbrock_jacobian, [-1.2, 1.0], UNBOUNDED, max_nfev=200)
    assert sol.converged
    np.testing.assert_allclose(sol.x, [1.0, 1.0], atol=1e-8)
    assert sol.cost < 1e-20


def test_levenberg_marquardt_recovers_an_exponential_decay_exactly():
    t = np.linspace(0.0, 2.0, 40)
    y = 3.0 * np.exp(-1.7 * t)

    def resid(p):
        return p[0] * np.exp(-p[1] * t) - y

    def jac(p):
        e = np.exp(-p[1] * t)
        return np.column_stack([e, -p[0] * t * e])

    sol = levenberg_marquardt(resid, jac, [1.0, 0.2], UNBOUNDED)
    np.testing.assert_allclose(sol.x, [3.0, 1.7], rtol=1e-9)


def test_levenberg_marquardt_stops_on_an_active_bound_at_the_constrained_minimum():
    # min (x0 - 3)^2 + (x1 + 1)^2 over 0 <= x <= 2: the box's corner nearest (3, -1), (2, 0),
    # where both gradients point out of the box (the KKT point).
    def resid(x):
        return np.array([x[0] - 3.0, x[1] + 1.0])

    sol = levenberg_marquardt(resid, lambda x: np.eye(2), [1.0, 1.0], (np.zeros(2), np.full(2, 2.0)))
    np.testing.assert_allclose(sol.x, [2.0, 0.0], atol=1e-12)
    assert sol.converged
    assert sol.cost == pytest.approx(0.5 * (1.0 + 1.0))


def test_levenberg_marquardt_never_leaves_the_bounds():
    seen = []

    def resid(x):
        seen.append(x.copy())
        return _rosenbrock(x)

    lb, ub = np.array([-2.0, -0.5]), np.array([0.5, 0.4])
    sol = levenberg_marquardt(resid, _rosenbrock_jacobian, [-1.2, 0.3], (lb, ub))
    assert all(np.all(x >= lb) and np.all(x <= ub) for x in seen)
    # the constrained minimum lies on x0 = sqrt(0.4) ~ 0.632 > 0.5: on the bound x0 = 0.5 the best
    # x1 is 0.25, inside its box
    np.testing.assert_allclose(sol.x, [0.5, 0.25], atol=1e-7)


def test_levenberg_marquardt_refuses_a_start_where_the_residual_is_not_finite():
    with pytest.raises(ValueError, match="not finite"):
        levenberg_marquardt(lambda x: np.array([np.nan if x[0] < 0 else x[0]]), lambda x: np.ones((1, 1)), [-1.0],
                            (np.array([-np.inf]), np.array([np.inf])))


def test_levenberg_marquardt_stops_at_max_nfev():
    sol = levenberg_marquardt(_rosenbrock, _rosenbrock_jacobian, [-1.2, 1.0], UNBOUNDED, max_nfev=3)
    assert sol.nfev <= 3 and not sol.converged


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
