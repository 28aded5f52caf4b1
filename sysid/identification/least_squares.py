"""Weighted least squares from several starts, and 1-sigma parameter errors from the Jacobian.

Every fit of the identification goes through these: the full model (:mod:`sysid.identification.full_fit`,
and its one-mode comparison), the reduced model without a full model, and the uncertainties of the
constrained reduced fit (:mod:`sysid.identification.reduced_fit`), so the start selection and the
covariance rule are the same for all of them.

Notes
-----
The covariance of the parameters theta at the solution is the Gauss-Newton one,

    cov(theta) = s^2 (J^T J)^+,   s^2 = |r|^2 / max(m - n, 1),

with J the m x n Jacobian of the residuals r (real and imaginary parts stacked) and s^2 the residual
variance: the fits' weights are relative (a floor of 2 % of |G| besides the ETFE's spread), so the
scale of the errors comes from the residuals themselves (Pintelon & Schoukens, *System
Identification*, 2nd ed., Sec. 7.2.5). For theta = log p, the error of p is p sd(theta) to first order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

__all__ = ["best_of_starts", "central_jacobian", "standard_errors"]


def best_of_starts(residuals: Callable[[np.ndarray], np.ndarray], starts: Iterable, **options):
    """``scipy.optimize.least_squares`` from every start; the solution of lowest cost, or None.

    Parameters
    ----------
    residuals : callable
        theta -> real residual vector.
    starts : iterable of array_like
        Start points, tried in order; at equal cost the earlier wins.
    **options
        Passed to ``least_squares`` (``bounds``, ``max_nfev``, ``xtol``, ``ftol``); the variables are
        scaled by the Jacobian (``x_scale="jac"``) unless given.

    Returns
    -------
    scipy.optimize.OptimizeResult or None
        None when every start failed (a ``ValueError`` or ``LinAlgError`` from the solver, e.g. a
        residual that is not finite at the start).
    """
    from scipy.optimize import least_squares

    options.setdefault("x_scale", "jac")
    best = None
    for theta0 in starts:
        try:
            sol = least_squares(residuals, np.asarray(theta0, dtype=float), **options)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    return best


def standard_errors(jac, residuals) -> np.ndarray:
    """1-sigma errors of the parameters: sqrt(diag(s^2 (J^T J)^+)) (module docstring).

    A singular value decomposition that does not converge gives infinite errors (undetermined).
    """
    J = np.asarray(jac, dtype=float)
    r = np.asarray(residuals, dtype=float)
    dof = max(J.shape[0] - J.shape[1], 1)
    try:
        cov = np.linalg.pinv(J.T @ J) * (r @ r) / dof
    except np.linalg.LinAlgError:
        cov = np.full((J.shape[1], J.shape[1]), np.inf)
    return np.sqrt(np.clip(np.diag(cov), 0, None))


def central_jacobian(fun: Callable[[np.ndarray], np.ndarray], x, *, step: float = 1e-6) -> np.ndarray:
    """Jacobian of ``fun`` at ``x`` by central differences, (fun(x + h e_i) - fun(x - h e_i)) / 2h."""
    x = np.asarray(x, dtype=float)
    columns = []
    for i in range(x.size):
        d = np.zeros(x.size)
        d[i] = step
        columns.append((fun(x + d) - fun(x - d)) / (2 * step))
    return np.column_stack(columns)
