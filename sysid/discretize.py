"""Discretising the cancellation model for the servo loop (paper Sec. 6: "a Tustin approximation").

One function, :func:`discretize_reduced`, makes the (b, a) that ``teleid export`` writes, that
``teleid verify`` runs on the logged force, and that :mod:`sysid.loop` evaluates in Eq. 6, so the
three always agree. :func:`check_stable` is the pole check every filter passes before it is written
or loaded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .models import ReducedModel

# A pole this close to the unit circle counts as on it: its time constant (> 1e9 samples) makes the
# filter an integrator in double precision, which would let the cancellation drift without bound.
POLE_RADIUS_LIMIT = 1.0 - 1e-9


@dataclass(frozen=True)
class DiscreteTF:
    """A discrete transfer function in powers of z^-1 (``scipy.signal.lfilter`` convention).

    ``b`` and ``a`` have equal length, ``a[0] == 1``; input force [N], output position [m].
    """

    b: tuple[float, ...]
    a: tuple[float, ...]
    sample_rate_hz: float
    method: str = "tustin"
    prewarp_hz: float | None = None

    @property
    def ba(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.b), np.array(self.a)

    def poles(self) -> np.ndarray:
        return np.roots(self.a)

    def response(self, f_hz) -> np.ndarray:
        """H(e^{j 2 pi f / fs}) [m/N]."""
        from .loop import filter_response

        return filter_response(self.b, self.a, f_hz, self.sample_rate_hz)


def tustin(num, den, fs_hz: float, *, prewarp_hz: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear (Tustin) discretisation of a continuous transfer function, optionally prewarped.

    Parameters
    ----------
    num, den : array_like
        Numerator and denominator of H(s) in descending powers of s.
    fs_hz : float
        Sample rate [Hz]; T = 1/fs_hz.
    prewarp_hz : float, optional
        Frequency [Hz] at which the discrete response is made to equal the continuous one; must lie
        strictly between 0 and Nyquist (fs_hz/2).

    Returns
    -------
    b, a : ndarray
        Coefficients in powers of z^-1, equal length, a[0] = 1.

    Notes
    -----
    Without prewarping, s = 2 fs (z - 1)/(z + 1) (``scipy.signal.bilinear``). With prewarping at
    w0 = 2 pi f0, s = (w0 / tan(w0 T/2)) (z - 1)/(z + 1), i.e. ``bilinear`` with the effective rate
    fs' = w0 / (2 tan(w0 T/2)); then z = e^{j w0 T} maps to s = j w0 exactly, so H_d(e^{j w0 T}) =
    H(j w0) (Franklin, Powell & Workman, *Digital Control of Dynamic Systems*, 3rd ed., Sec. 6.3.2).
    """
    from scipy.signal import bilinear

    fs_hz = _check_rate(fs_hz)
    fs_eff = fs_hz
    if prewarp_hz is not None:
        prewarp_hz = float(prewarp_hz)
        nyquist = fs_hz / 2
        if np.isnan(prewarp_hz) or prewarp_hz <= 0:
            raise ParameterError(f"prewarp frequency {prewarp_hz!r} Hz must be positive")
        if prewarp_hz >= nyquist:
            raise ParameterError(
                f"prewarp frequency {prewarp_hz:g} Hz must be below Nyquist ({nyquist:g} Hz at {fs_hz:g} Hz)"
            )
        w0 = 2 * np.pi * prewarp_hz
        fs_eff = w0 / (2 * np.tan(w0 / (2 * fs_hz)))
    b, a = bilinear(np.atleast_1d(np.asarray(num, float)), np.atleast_1d(np.asarray(den, float)), fs=fs_eff)
    b = np.atleast_1d(b).astype(float)
    a = np.atleast_1d(a).astype(float)
    n = max(len(b), len(a))
    b = np.concatenate([b, np.zeros(n - len(b))])
    a = np.concatenate([a, np.zeros(n - len(a))])
    return b / a[0], a / a[0]


def discretize_reduced(
    reduced: ReducedModel, fs_hz: float, *, prewarp_hz: float | None = None
) -> DiscreteTF:
    """The cancellation filter Ghat(z): Tustin discretisation of Eq. 7 at the loop rate.

    Parameters
    ----------
    reduced : ReducedModel
        Ghat_f(s) = 1/(m s^2 + b s + k); every parameter must be finite and positive.
    fs_hz : float
        The servo loop rate [Hz].
    prewarp_hz : float, optional
        See :func:`tustin`.

    Returns
    -------
    DiscreteTF
        Second order: b and a have three coefficients each; its poles are checked to lie inside
        the unit circle.

    Raises
    ------
    ParameterError
        A non-positive or non-finite parameter, a bad rate or prewarp frequency, or an unstable
        result.
    """
    for name, value in reduced.parameters().items():
        if not np.isfinite(value) or value <= 0:
            raise ParameterError(
                f"reduced model {name} = {value!r} must be positive (a cancellation filter needs "
                "positive mass, damping and stiffness)"
            )
    b, a = tustin(*reduced.tf(), fs_hz, prewarp_hz=prewarp_hz)
    check_stable(b, a, where="cancellation filter")
    return DiscreteTF(
        b=tuple(float(v) for v in b),
        a=tuple(float(v) for v in a),
        sample_rate_hz=float(fs_hz),
        method="tustin",
        prewarp_hz=None if prewarp_hz is None else float(prewarp_hz),
    )


def check_stable(b, a, *, where: str = "filter", error=ParameterError) -> np.ndarray:
    """Refuse a discrete filter with a pole on or outside the unit circle; return its poles.

    Parameters
    ----------
    b, a : array_like
        Coefficients in powers of z^-1; ``a[0]`` must be non-zero.
    where : str
        Names the filter in the message.
    error : exception class
        Raised on failure (:class:`ParameterError` by default; the filter reader passes
        :class:`InputError`).

    Notes
    -----
    With a(z^-1) = a0 + a1 z^-1 + ... + an z^-n, the poles are the roots of a0 z^n + ... + an,
    i.e. ``numpy.roots(a)``. A pole with |p| >= 1 - 1e-9 (:data:`POLE_RADIUS_LIMIT`) counts as on
    the circle.
    """
    b = np.asarray(b, dtype=float)
    a = np.asarray(a, dtype=float)
    if a.ndim != 1 or b.ndim != 1 or a.size == 0 or b.size == 0:
        raise error(f"{where}: b and a must be non-empty 1-D coefficient lists")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise error(f"{where}: coefficients must be finite")
    if a[0] == 0:
        raise error(f"{where}: a[0] = 0; the filter is not causal")
    poles = np.roots(a)
    if poles.size:
        radius = np.abs(poles)
        i = int(np.argmax(radius))
        if radius[i] >= POLE_RADIUS_LIMIT:
            raise error(
                f"{where}: pole {poles[i]:.6g} has |p| = {radius[i]:.12g}, on or outside the unit "
                f"circle (must be below {POLE_RADIUS_LIMIT!r}); the filter would be unstable"
            )
    return poles


def _check_rate(fs_hz) -> float:
    fs = float(fs_hz)
    if not np.isfinite(fs) or fs <= 0:
        raise ParameterError(f"sample rate {fs_hz!r} Hz must be positive and finite")
    if fs > 1e6:
        raise ParameterError(f"sample rate {fs:g} Hz exceeds 1 MHz")
    return fs
