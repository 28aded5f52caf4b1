"""Discretising the cancellation model for the servo loop (paper Sec. 6: "a Tustin approximation").

One function, :func:`discretize_reduced`, makes the filter that ``teleid export`` writes, that
``teleid verify`` runs on the logged force, and that :mod:`sysid.teleoperation.internal_loop`
evaluates in Eq. 6, so the three always agree: the Tustin map of :func:`sysid.sampled.tustin`, its
poles checked by :func:`sysid.sampled.check_stable` before the filter is written or loaded.
"""

from __future__ import annotations

import numpy as np

from sysid.checks import check_positive
from sysid.models import ReducedModel
from sysid.sampled import DiscreteFilter, check_stable, tustin

__all__ = ["default_cancellation_filter", "discretize_reduced", "reduced_from_truth", "tustin_ba"]


def discretize_reduced(
    reduced: ReducedModel, fs_hz: float, *, prewarp_hz: float | None = None
) -> DiscreteFilter:
    """The cancellation filter Ghat(z): Tustin discretisation of Eq. 7 at the loop rate.

    Parameters
    ----------
    reduced : ReducedModel
        Ghat_f(s) = 1/(m s^2 + b s + k); every parameter must be finite and positive.
    fs_hz : float
        The servo loop rate [Hz].
    prewarp_hz : float, optional
        See :func:`sysid.sampled.tustin`.

    Returns
    -------
    DiscreteFilter
        Second order: b and a have three coefficients each, its poles inside the unit circle;
        ``reduced`` is the model given.

    Raises
    ------
    ParameterError
        A non-positive or non-finite parameter, a bad rate or prewarp frequency, or an unstable
        result.
    """
    for name, value in reduced.parameters().items():
        check_positive(value, f"reduced model {name}")
    b, a = tustin(*reduced.tf(), fs_hz, prewarp_hz=prewarp_hz)
    check_stable(b, a, where="cancellation filter")
    return DiscreteFilter(b, a, fs_hz, method="tustin", prewarp_hz=prewarp_hz, reduced=reduced)


def reduced_from_truth(master) -> ReducedModel:
    """The structural mode of the true Gf as a reduced model (the default cancellation model).

    Notes
    -----
    Gf(s) = sum over the two pole pairs of r/(s - p) + conj; the structural pair's term is
    (n1 s + n0)/(s^2 + c1 s + w^2) with n1 ~ 0 for light damping, so G_hat = 1/(m s^2 + b s + k)
    with m = 1/n0, b = c1/n0, k = w^2/n0 (paper Eq. 7: the mode the cancellation must capture).
    """
    from scipy.signal import residue

    num, den = master.tf()
    r, p, _ = residue(num, den)
    i = int(np.argmax(np.abs(p) * (p.imag > 0)))
    pi, ri = p[i], r[i]
    n0 = -2.0 * (ri * np.conj(pi)).real
    w2, c1 = abs(pi) ** 2, -2.0 * pi.real
    return ReducedModel(mass=float(1 / n0), damping=float(c1 / n0), stiffness=float(w2 / n0))


def tustin_ba(model, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the Tustin discretisation of a model's tf() (the reduced G_hat = 1/(m s^2 + b s + k) as
    ``teleid export`` writes it, or any other model with ``tf()``): :func:`sysid.sampled.tustin`."""
    num, den = model.tf()
    return tustin(num, den, fs_hz)


def default_cancellation_filter(testbed) -> tuple[tuple, str]:
    """The cancellation filter a simulation uses when the user gives none: ``((b, a), description)``.

    The Tustin map, at the testbed's loop rate, of :func:`reduced_from_truth` of the testbed's true
    master: what a perfect identification of the structural mode would export.
    """
    red = reduced_from_truth(testbed.master_model())
    desc = (
        "default (no --filter): Tustin of the testbed's true structural mode, "
        f"m={red.mass:.4g} kg, b={red.damping:.4g} N s/m, k={red.stiffness:.4g} N/m"
    )
    return tustin_ba(red, testbed.loop.rate_hz), desc
