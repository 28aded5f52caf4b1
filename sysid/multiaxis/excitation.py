"""Exciting a master with N axes: a one-axis design played on one axis at a time, or a multisine
on every axis at once with the signs of a Hadamard matrix, one sign pattern per segment, so that the
N columns of the response are separated at every excited bin."""

from __future__ import annotations

import numpy as np

from sysid.errors import ParameterError
from sysid.io.axis_log import MAX_AXES
from sysid.io.excitation_file import Excitation

__all__ = ["AXIS_LAYOUTS", "AXIS_SETTLE_S", "for_axes", "hadamard_matrix"]

AXIS_LAYOUTS = ("segments", "hadamard")  # one axis at a time; every axis at once with Hadamard signs


# The zero force after each segment of a sweep played one axis at a time (``teleid excite --axes N``
# when --tail is not given): the estimate takes each segment as a record from rest to rest, and a
# master held by a hand (its 3 Hz mode damped at 0.35: time constant 0.15 s) rings down to 0.1 % in 1 s.
AXIS_SETTLE_S = 1.0


def hadamard_matrix(order: int) -> np.ndarray:
    """Sylvester's Hadamard matrix of ``order`` (a power of two): entries +-1, H^T H = order I."""
    if isinstance(order, bool) or not isinstance(order, int) or order < 1 or order & (order - 1):
        raise ParameterError(f"order = {order!r} must be a power of two")
    h = np.ones((1, 1))
    while h.shape[0] < order:
        h = np.block([[h, h], [h, -h]])
    return h


def for_axes(exc: Excitation, n_axes: int) -> Excitation:
    """The one-axis excitation ``exc`` played on ``n_axes`` axes: force of shape (samples, N).

    Parameters
    ----------
    exc : Excitation
        A one-axis design (:func:`swept_sine`, :func:`random_binary`, :func:`multisine`).
    n_axes : int
        N, 2 to 16.

    Returns
    -------
    Excitation
        ``attrs`` adds ``n_axes``, ``axis_layout`` (:data:`AXIS_LAYOUTS`), ``segment_samples`` and
        ``hadamard_order`` (1 for segments) to the design's own.

    Notes
    -----
    A multisine (``attrs["period_samples"]``) is played on every axis at once in N_h segments,
    N_h = 2^ceil(log2 N), segment b with sign H[b, j] on axis j (:func:`hadamard_matrix`): over the
    segments sum_b U_b U_b^H = N_h |U(k)|^2 I at every excited bin k, so the N columns of G are
    separated with equal weight while every axis is excited all the time. A sign change starts a
    transient that lasts about the device's slowest time constant, so the estimate drops the first
    period of every segment, as it drops the first period of a one-axis multisine.

    Any other excitation (a sweep, a random binary signal) is played on one axis at a time: N
    segments, axis j's the design, the others at zero force. Each segment is taken as a record that
    starts and ends at rest, so the design's ``tail_s`` must let the device settle
    (:data:`AXIS_SETTLE_S` by default in ``teleid excite``).

    Examples
    --------
    >>> from sysid.identification.excitation import MultisineDesign, multisine
    >>> from sysid.multiaxis.excitation import for_axes
    >>> ms = for_axes(multisine(MultisineDesign(f_lo_hz=1.0, f_hi_hz=200.0, duration_s=4.0, periods=4)), 3)
    >>> ms.force_n.shape, ms.attrs["axis_layout"], ms.attrs["hadamard_order"]
    ((80000, 3), 'hadamard', 4)
    """
    if isinstance(n_axes, bool) or not isinstance(n_axes, int) or not 2 <= n_axes <= MAX_AXES:
        raise ParameterError(f"n_axes = {n_axes!r} must be a whole number from 2 to {MAX_AXES}")
    if exc.force_n.ndim != 1:
        raise ParameterError(f"the excitation already has {exc.n_axes} axes")
    f = exc.force_n
    if exc.attrs and "period_samples" in exc.attrs:
        order = 1 << (n_axes - 1).bit_length()
        signs = hadamard_matrix(order)[:, :n_axes]
        force = np.concatenate([f[:, None] * row[None, :] for row in signs])
        layout = "hadamard"
    else:
        order = 1
        force = np.zeros((f.size * n_axes, n_axes))
        for j in range(n_axes):
            force[j * f.size:(j + 1) * f.size, j] = f
        layout = "segments"
    attrs = {**(exc.attrs or {}), "n_axes": n_axes, "axis_layout": layout, "segment_samples": int(f.size),
             "hadamard_order": order}
    return Excitation(force_n=force, sample_rate_hz=exc.sample_rate_hz, design=exc.design, attrs=attrs)
