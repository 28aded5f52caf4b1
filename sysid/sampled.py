"""The sampled-data toolbox: zero-order-hold and Tustin discretisation, discrete responses, the TDF2 step.

Every stage that turns a continuous model into what a 5 kHz loop or a log sees uses these: the fits,
the exported filter and its C header, the simulator and the Nyquist prediction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.checks import check_prewarp, check_rate
from sysid.errors import ParameterError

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
        from sysid.sampled import filter_response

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
    s = c (z - 1)/(z + 1) with c = 2 fs without prewarping (``scipy.signal.bilinear``) and
    c = w0 / tan(w0 T/2) prewarped at w0 = 2 pi f0 (``bilinear`` at the rate c/2); then z = e^{j w0 T}
    maps to s = j w0 exactly, so H_d(e^{j w0 T}) = H(j w0) (Franklin, Powell & Workman, *Digital
    Control of Dynamic Systems*, 3rd ed., Sec. 6.3.2). :func:`tustin_response` evaluates the same
    map without forming (b, a).

    ``bilinear`` drops numerator coefficients below 1e-14 as leading zeros (its ``normalize``); a
    1/(m s^2 + b s + k) at a high rate has coefficients ~1/(4 m fs^2) (6e-15 for 1000 kg at 200 kHz)
    and would lose one. Then the numerator is transformed again at a power-of-two scale, which is
    exact: a filter that kept its coefficients is unchanged to the bit.

    Examples
    --------
    The paper's reduced model at the 5 kHz loop rate, prewarped at its 72 Hz resonance:

    >>> import numpy as np
    >>> from sysid.sampled import filter_response, tustin
    >>> num, den = [1.0], [0.12, 5.4, 24_500.0]
    >>> b, a = tustin(num, den, 5000.0, prewarp_hz=72.0)
    >>> len(b), len(a), float(a[0])
    (3, 3, 1.0)
    >>> h_d = filter_response(b, a, [72.0], 5000.0)[0]
    >>> h_c = 1.0 / np.polyval(den, 2j * np.pi * 72.0)
    >>> bool(np.isclose(h_d, h_c, rtol=1e-12))
    True
    """
    fs_hz = check_rate(fs_hz)
    scale = _tustin_scale(fs_hz, check_prewarp(prewarp_hz, fs_hz))
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    b, a = _bilinear(num, den, scale)
    if b.size < a.size:
        gain = 2.0 ** -np.frexp(np.max(np.abs(b)))[1]
        b, a = _bilinear(num * gain, den, scale)
        b = np.concatenate([np.zeros(a.size - b.size), b / gain])
    return b / a[0], a / a[0]


def tustin_response(num, den, f_hz, fs_hz: float, *, prewarp_hz: float | None = None) -> np.ndarray:
    """The response of :func:`tustin` (num, den, fs_hz, prewarp_hz) at z = e^{j 2 pi f / fs}.

    Notes
    -----
    The map s = c (z - 1)/(z + 1) sends z = e^{jwT} to s_w = j c tan(wT/2), so the filter's response
    is H(s_w), evaluated here directly with the same c as :func:`tustin` (2 fs, or w0 / tan(w0 T/2)
    prewarped): the numbers of ``filter_response(*tustin(...), f, fs)`` to rounding, without the
    coefficients (the fits and the loop tuning call it thousands of times).
    """
    fs_hz = check_rate(fs_hz)
    scale = _tustin_scale(fs_hz, check_prewarp(prewarp_hz, fs_hz))
    s = 1j * scale * np.tan(np.pi * np.asarray(f_hz, dtype=float) / fs_hz)
    return np.polyval(np.asarray(num, dtype=float), s) / np.polyval(np.asarray(den, dtype=float), s)


def _tustin_scale(fs_hz: float, prewarp_hz: float | None) -> float:
    """c in s = c (z - 1)/(z + 1): 2 fs, or w0 / tan(w0 T/2) to be exact at w0 = 2 pi prewarp_hz."""
    if prewarp_hz is None:
        return 2.0 * fs_hz
    w0 = 2 * np.pi * prewarp_hz
    return float(w0 / np.tan(w0 / (2 * fs_hz)))


def _bilinear(num: np.ndarray, den: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.bilinear`` for s = scale (z - 1)/(z + 1), its coefficient warning silenced
    (:func:`tustin` restores what it would drop)."""
    import warnings

    from scipy.signal import BadCoefficients, bilinear

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BadCoefficients)
        b, a = bilinear(num, den, fs=scale / 2)
    return np.atleast_1d(b).astype(float), np.atleast_1d(a).astype(float)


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


def z_at(f_hz: np.ndarray, fs_hz: float) -> np.ndarray:
    return np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) / fs_hz)


def ss_zoh_response(A, B, C, D, f_hz, fs_hz) -> np.ndarray:
    """Frequency response C (zI - Ad)^-1 Bd + D of the ZOH discretisation, at z = exp(j 2 pi f/fs).

    Returns an array of shape (len(f), n_outputs, n_inputs).
    """
    Ad, Bd = zoh_matrices(np.asarray(A, float), np.asarray(B, float), 1.0 / fs_hz)
    z = z_at(np.atleast_1d(f_hz), fs_hz)
    n = Ad.shape[0]
    # Diagonalise once: (zI - Ad)^-1 = V diag(1/(z - lam)) V^-1.
    lam, V = np.linalg.eig(Ad)
    left = np.asarray(C) @ V  # (p, n)
    right = np.linalg.solve(V, Bd)  # (n, m)
    inv = 1.0 / (z[:, None] - lam[None, :])  # (nf, n)
    H = np.einsum("pn,fn,nm->fpm", left, inv, right) + np.asarray(D)[None]
    del n
    return H


def filter_response(b, a, f_hz, fs_hz) -> np.ndarray:
    """Response of a discrete filter given in powers of z^-1 (scipy.signal.lfilter convention)."""
    zi = 1.0 / z_at(np.atleast_1d(f_hz), fs_hz)  # z^-1
    b = np.asarray(b, dtype=float)
    a = np.asarray(a, dtype=float)
    return np.polyval(b[::-1], zi) / np.polyval(a[::-1], zi)


def zoh_matrices(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: (Ad, Bd) from expm([[A, B], [0, 0]] dt)."""
    from scipy.linalg import expm

    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * dt_s)
    return E[:n, :n], E[:n, n:]


def tf_zoh_response(num, den, f_hz, fs_hz: float) -> np.ndarray:
    """ZOH discretisation of a strictly proper G(s) = num/den with distinct poles, at exp(jwT).

    With G(s)/s = G(0)/s + sum_i r_i / (p_i (s - p_i)), r_i = num(p_i)/den'(p_i), the sampled step
    response is G(0) + sum_i (r_i/p_i) e^{p_i k T}, hence

        G_zoh(z) = G(0) + (1 - z^-1) sum_i (r_i/p_i) / (1 - e^{p_i T} z^-1),

    the same as :func:`sysid.sampled.ss_zoh_response` (position sampled before the held force acts)
    but without a matrix exponential per call. A pole at s = 0 (a free mass) is handled by the
    state-space route.
    """
    from sysid.sampled import ss_zoh_response

    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    poles = np.roots(den)
    T = 1.0 / fs_hz
    zi = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) * T)
    dpoly = np.polyder(den)
    sep = np.min(np.abs(poles[:, None] - poles[None, :]) + np.eye(poles.size) * 1e300) if poles.size > 1 else 1.0
    if np.min(np.abs(poles)) < 1e-9 * max(np.max(np.abs(poles)), 1.0) or sep < 1e-6 * np.max(np.abs(poles)):
        from scipy.signal import tf2ss

        A, B, C, D = tf2ss(num, den)
        return ss_zoh_response(A, B, C, D, f_hz, fs_hz)[:, 0, 0]
    r = np.polyval(num, poles) / np.polyval(dpoly, poles)
    g0 = np.polyval(num, 0.0) / np.polyval(den, 0.0)
    terms = (r / poles)[None, :] / (1.0 - np.exp(poles * T)[None, :] * zi[:, None])
    return g0 + (1.0 - zi) * terms.sum(axis=1)


def tdf2_step(b, a, z, x):
    """One transposed-direct-form-II step (scipy.signal.lfilter's order of operations); updates z."""
    y = z[0] + b[0] * x if z else b[0] * x
    n = len(z)
    for i in range(n - 1):
        z[i] = z[i + 1] + b[i + 1] * x - a[i + 1] * y
    if n:
        z[n - 1] = b[n] * x - a[n] * y
    return y

