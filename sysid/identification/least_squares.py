"""Bounded nonlinear least squares, and 1-sigma parameter errors from the Jacobian.

:func:`levenberg_marquardt` is the trust-region Levenberg-Marquardt method (More, 1978; MINPACK's
lmder) in variables scaled by the Jacobian's column norms, a variable at a bound held while its
gradient points out, each step clipped to the box; the stopping rules are
``scipy.optimize.least_squares``'s, without its import (0.6 s of a rig-size fit's 2 s).
:func:`standard_errors`: the Gauss-Newton s^2 (J^T J)^+, s^2 = |r|^2 / max(m - n, 1) (Pintelon &
Schoukens, *System Identification*, 2nd ed., Sec. 7.2.5).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Solution", "central_jacobian", "levenberg_marquardt", "standard_errors"]


@dataclass(frozen=True)
class Solution:
    """``x``, ``cost`` = |r|^2 / 2 there, the evaluations, and whether a stopping rule ended it."""

    x: np.ndarray
    cost: float
    nfev: int
    njev: int
    converged: bool


def levenberg_marquardt(residual: Callable[[np.ndarray], np.ndarray], jacobian: Callable[[np.ndarray], np.ndarray],
                        x0, bounds: tuple[np.ndarray, np.ndarray], *, max_nfev: int = 200, xtol: float = 1e-10,
                        ftol: float = 1e-10, gtol: float = 1e-10) -> Solution:
    """Minimise |residual(x)|^2 / 2 over the box ``bounds`` = (lb, ub) from ``x0``.

    ``residual`` maps x to the real residual (m,), ``jacobian`` to its (m, n) Jacobian; ``max_nfev``
    counts residual evaluations; a step shorter than xtol (xtol + |x|), a cost decrease below ftol of
    the cost, or a scaled gradient below gtol ends the search. ValueError when the residual or the
    Jacobian is not finite at the start.
    """
    lb, ub = (np.asarray(b, dtype=float) for b in bounds)
    x = np.clip(np.asarray(x0, dtype=float), lb, ub)
    r = np.asarray(residual(x), dtype=float)
    J = np.asarray(jacobian(x), dtype=float)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        raise ValueError("the residual is not finite at the start")
    nfev, njev, cost = 1, 1, 0.5 * float(r @ r)
    scale = _column_norms(J, np.zeros(x.size))
    radius = _norm(x * scale) or 1.0
    converged = False
    while nfev < max_nfev and not converged:
        g = J.T @ r
        free = ~(((x <= lb) & (g > 0)) | ((x >= ub) & (g < 0)))
        if not free.any() or np.max(np.abs(g[free] / scale[free])) <= gtol * max(cost, 1e-300) ** 0.5:
            converged = True
            break
        U, S, Vt = np.linalg.svd(J[:, free] / scale[free], full_matrices=False)
        projected = U.T @ r
        while nfev < max_nfev:
            scaled = _trust_region_step(S, Vt, projected, radius)
            step = np.zeros(x.size)
            step[free] = scaled / scale[free]
            x_new = np.clip(x + step, lb, ub)
            step = x_new - x
            model = r + J @ step
            predicted = cost - 0.5 * float(model @ model)
            r_new = np.asarray(residual(x_new), dtype=float)
            nfev += 1
            cost_new = 0.5 * float(r_new @ r_new) if np.all(np.isfinite(r_new)) else np.inf
            gain = (cost - cost_new) / predicted if predicted > 0 else -1.0
            length = _norm(step * scale)
            if gain < 0.25:
                radius = 0.25 * length
            elif gain > 0.75 and length >= 0.95 * radius:
                radius *= 2.0
            small_step = _norm(step) <= xtol * (xtol + _norm(x))
            if gain > 0:
                converged = small_step or cost - cost_new <= ftol * cost
                x, r, cost = x_new, r_new, cost_new
                if not converged:
                    J_new = np.asarray(jacobian(x), dtype=float)
                    njev += 1
                    if not np.all(np.isfinite(J_new)):
                        converged = True
                        break
                    J, scale = J_new, _column_norms(J_new, scale)
                break
            if small_step or radius == 0.0:
                converged = True
                break
    return Solution(x=x, cost=cost, nfev=nfev, njev=njev, converged=converged)


def _trust_region_step(S: np.ndarray, Vt: np.ndarray, projected: np.ndarray, radius: float) -> np.ndarray:
    """The scaled step minimising |J_s h + r| within ``radius``: Gauss-Newton, or damped (More-Hebden)."""
    keep = S > 1e-12 * S[0]
    gauss_newton = -(Vt[keep].T @ (projected[keep] / S[keep]))
    if _norm(gauss_newton) <= radius:
        return gauss_newton
    sp = S * projected
    mu = 0.0
    for _ in range(20):
        h2 = sp / (S * S + mu)
        norm = _norm(h2)
        if abs(norm - radius) <= 1e-3 * radius:
            break
        slope = float(np.sum(h2 * h2 / (S * S + mu))) / norm**3
        mu = max(mu + (1.0 / radius - 1.0 / norm) / slope, 0.0)
    return -(Vt.T @ (sp / (S * S + mu)))


def _norm(v: np.ndarray) -> float:
    """|v| of a real vector, without numpy.linalg.norm's dispatch."""
    return math.sqrt(float(v @ v))


def _column_norms(J: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """The variables' scales: the largest column norm seen so far (zero columns: 1)."""
    norms = np.maximum(np.linalg.norm(J, axis=0), previous)
    return np.where(norms > 0, norms, 1.0)


def standard_errors(jac, residuals) -> np.ndarray:
    """1-sigma errors sqrt(diag(s^2 (J^T J)^+)); infinite where the SVD fails."""
    J = np.asarray(jac, dtype=float)
    r = np.asarray(residuals, dtype=float)
    dof = max(J.shape[0] - J.shape[1], 1)
    try:
        cov = np.linalg.pinv(J.T @ J) * (r @ r) / dof
    except np.linalg.LinAlgError:
        cov = np.full((J.shape[1], J.shape[1]), np.inf)
    return np.sqrt(np.clip(np.diag(cov), 0, None))


def central_jacobian(fun: Callable[[np.ndarray], np.ndarray], x, *, step: float = 1e-6) -> np.ndarray:
    """Jacobian of ``fun`` at ``x`` by central differences."""
    x = np.asarray(x, dtype=float)
    columns = []
    for i in range(x.size):
        d = np.zeros(x.size)
        d[i] = step
        columns.append((fun(x + d) - fun(x - d)) / (2 * step))
    return np.column_stack(columns)
