"""The sampled-data toolbox: zero-order-hold and Tustin discretisation, discrete responses, the filter.

Every stage that turns a continuous model into what a 5 kHz loop or a log sees uses these, so that
the fits, the exported filter and its C header, the simulator and the Nyquist prediction cannot
drift apart:

* zero-order hold (the log and the plant: the force is held over each period):
  :func:`zoh_matrices`, :func:`ss_zoh_response`, :func:`tf_zoh_response`;
* Tustin (the cancellation filter, paper Sec. 6): :func:`tustin` makes (b, a), optionally
  prewarped, and :func:`tustin_response` evaluates the same map directly;
* discrete filters: :func:`filter_response`, :func:`check_stable`, :func:`tdf2_step` (one sample of
  the transposed direct form II, in ``scipy.signal.lfilter``'s order of operations) and
  :class:`DiscreteFilter`, the filter ``teleid export`` writes and the controller runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sysid.checks import check_prewarp, check_rate
from sysid.errors import ParameterError
from sysid.models import ReducedModel

__all__ = [
    "CANCELLATION_METHODS",
    "POLE_RADIUS_LIMIT",
    "DiscreteFilter",
    "FactoredNumerator",
    "check_stable",
    "filter_response",
    "float32_deviation",
    "lfilter_float32",
    "modified_z_from_poles",
    "ss_zoh_response",
    "tdf2_step",
    "tf_zoh_response",
    "zoh_coefficients",
    "zoh_filter",
    "zoh_response",
    "tustin",
    "tustin_response",
    "tustin_s",
    "z_at",
    "zoh_matrices",
]

# How a reduced model becomes the filter the loop runs: "tustin" (paper Sec. 6) for the bare
# 1/(m s^2 + b s + k), "zoh" (the exact sampled chain) otherwise (:attr:`sysid.chain.Chain.filter_method`).
CANCELLATION_METHODS = ("tustin", "zoh")


# A pole this close to the unit circle counts as on it: its time constant (> 1e9 samples) makes the
# filter an integrator in double precision, which would let the cancellation drift without bound.
POLE_RADIUS_LIMIT = 1.0 - 1e-9


# ------------------------------------------------------------------------------- zero-order hold


def zoh_matrices(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: (Ad, Bd) from expm([[A, B], [0, 0]] dt)."""
    from scipy.linalg import expm

    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * dt_s)
    return E[:n, :n], E[:n, n:]


def ss_zoh_response(A, B, C, D, f_hz, fs_hz: float) -> np.ndarray:
    """Frequency response C (zI - Ad)^-1 Bd + D of the ZOH discretisation, at z = exp(j 2 pi f/fs).

    Returns an array of shape (len(f), n_outputs, n_inputs).
    """
    Ad, Bd = zoh_matrices(np.asarray(A, float), np.asarray(B, float), 1.0 / fs_hz)
    z = z_at(np.atleast_1d(f_hz), fs_hz)
    # Diagonalise once: (zI - Ad)^-1 = V diag(1/(z - lam)) V^-1.
    lam, V = np.linalg.eig(Ad)
    left = np.asarray(C) @ V  # (p, n)
    right = np.linalg.solve(V, Bd)  # (n, m)
    inv = 1.0 / (z[:, None] - lam[None, :])  # (nf, n)
    return np.einsum("pn,fn,nm->fpm", left, inv, right) + np.asarray(D)[None]


def tf_zoh_response(num, den, f_hz, fs_hz: float) -> np.ndarray:
    """ZOH discretisation of a strictly proper G(s) = num/den with distinct poles, at exp(jwT).

    With G(s)/s = G(0)/s + sum_i r_i / (p_i (s - p_i)), r_i = num(p_i)/den'(p_i), the sampled step
    response is G(0) + sum_i (r_i/p_i) e^{p_i k T}, hence

        G_zoh(z) = G(0) + (1 - z^-1) sum_i (r_i/p_i) / (1 - e^{p_i T} z^-1),

    the same as :func:`ss_zoh_response` (position sampled before the held force acts)
    but without a matrix exponential per call. A pole at s = 0 (a free mass) is handled by the
    state-space route.
    """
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


def zoh_response(num, den, f_hz, fs_hz: float, *, delay_s: float = 0.0, output_order: int = 0) -> np.ndarray:
    """Exact sampled response of e^{-s tau} s^n num(s)/den(s), divided by (j w)^n, at exp(jwT).

    The input is held over each period (zero-order hold) and the output sampled at kT - tau, before
    input k acts: what a log of a held force command and a delayed sensor measures. ``output_order``
    n = 1 or 2 is a velocity or acceleration sensor; the result is divided by (j w)^n so that it
    compares with a position-normalised ETFE.

    Parameters
    ----------
    num, den : array_like
        G(s) in descending powers of s, proper.
    f_hz : array_like
        Frequencies [Hz].
    fs_hz : float
        Sample rate [Hz]; T = 1/fs_hz.
    delay_s : float
        tau >= 0 [s], any real (whole and fractional samples).
    output_order : {0, 1, 2}

    Notes
    -----
    With tau = (d + phi) T, 0 <= phi < 1, the modified z-transform of the step response gives

        H(z) = z^-(d+1) [ D + G(0) + (1 - z^-1) sum_i c_i lam_i^(1-phi) / (1 - lam_i z^-1) ],

    lam_i = e^{p_i T}, c_i = r_i/p_i (r_i the residues of the strictly proper part of
    s^n G(s), D its feed-through). For phi = 0 this is z^-d times :func:`tf_zoh_response`, and that
    form is used (Franklin, Powell & Workman, *Digital Control of Dynamic Systems*, 3rd ed.,
    Sec. 4.4.5). Repeated poles or a pole at s = 0 take the state-space route of
    :func:`ss_zoh_response`.

    Examples
    --------
    >>> import numpy as np
    >>> from sysid.sampled import tf_zoh_response, zoh_response
    >>> num, den, f = [1.0], [0.1, 2.0, 2e4], np.array([10.0, 70.0])
    >>> delayed = zoh_response(num, den, f, 5000.0, delay_s=3 / 5000.0)
    >>> bool(np.allclose(delayed, tf_zoh_response(num, den, f, 5000.0) * np.exp(-2j * np.pi * f * 3 / 5000)))
    True
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    fs_hz = check_rate(fs_hz)
    if not (np.isfinite(delay_s) and delay_s >= 0):
        raise ParameterError(f"delay_s = {delay_s!r} must be finite and >= 0")
    if output_order not in (0, 1, 2):
        raise ParameterError(f"output_order = {output_order!r} must be 0, 1 or 2")
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if output_order:
        num = np.polymul(num, np.r_[1.0, np.zeros(output_order)])
    T = 1.0 / fs_hz
    steps = delay_s * fs_hz
    d = int(np.floor(steps + 1e-9))
    phi = steps - d
    if phi < 1e-9:
        phi = 0.0
    zi = np.exp(-2j * np.pi * f * T)
    if phi == 0.0 and np.trim_zeros(num, "f").size < den.size:
        H = tf_zoh_response(num, den, f, fs_hz) * zi**d
    else:
        H = _modified_z_residues(num, den, f, T, d, phi)
        if H is None:
            H = _modified_z_response(num, den, f, T, d, phi)
    if output_order:
        H = H / (2j * np.pi * f) ** output_order
    return H


def _modified_z_residues(num, den, f, T, d, phi) -> np.ndarray | None:
    """The Notes' residue form of :func:`zoh_response` (:func:`modified_z_from_poles` with the poles of
    ``den``), or None for repeated poles or a pole at s = 0."""
    num = np.trim_zeros(num, "f")
    if num.size == 0:
        return np.zeros(f.size, dtype=complex)
    poles = np.roots(den)
    scale = max(float(np.max(np.abs(poles))), 1.0) if poles.size else 1.0
    if poles.size == 0 or np.min(np.abs(poles)) < 1e-9 * scale:
        return None
    if poles.size > 1:
        gaps = np.where(np.eye(poles.size, dtype=bool), np.inf, np.abs(poles[:, None] - poles[None, :]))
        if np.min(gaps) < 1e-6 * scale:
            return None
    return modified_z_from_poles(num[None, :], poles[None, :], np.array([den[0]]), f, 1.0 / T,
                                 np.array([(d + phi) * T]))[0]


def modified_z_from_poles(num, poles, lead, f_hz, fs_hz: float, delay_s, *, output_order: int = 0) -> np.ndarray:
    """:func:`zoh_response` of many models at once, each given by its numerator and its poles.

    The fits evaluate thousands of candidate models whose poles they know in closed form (a mode,
    a drive pole, a sensor's Butterworth filters), so no ``numpy.roots`` is needed, and one call
    evaluates a whole finite-difference Jacobian.

    Parameters
    ----------
    num : (B, m + 1) float, or FactoredNumerator
        Numerators in descending powers of s (m <= n), or as factors.
    poles : (B, n) complex
        The distinct poles of each model (conjugate pairs complete), none at s = 0.
    lead : (B,) float
        The denominators' leading coefficients: den(s) = lead prod_i (s - p_i).
    f_hz : (N,) float
    fs_hz : float
    delay_s : (B,) float
        tau >= 0 of each model [s].
    output_order : {0, 1, 2}
        As :func:`zoh_response`: s^n times the model, the result divided by (j w)^n.

    Returns
    -------
    (B, N) complex

    Notes
    -----
    The residue form of :func:`zoh_response`'s Notes, with tau = (d + phi) T:

        H(z) = z^-(d+1) [ G(0) + (1 - z^-1) sum_i (r_i / p_i) lam_i^(1-phi) / (1 - lam_i z^-1) ],

    r_i = num(p_i) / (lead prod_{j != i} (p_i - p_j)) the residues of the strictly proper part
    (a biproper model's feed-through D is in G(0)), lam_i = e^{p_i T}. For phi = 0 it equals
    z^-d times the plain ZOH response (sum_i r_i/p_i = -G(0)), so one formula serves every delay.
    Two poles closer than 1e-7 of their size (a drive pole on a sensor's corner) would make the
    residues cancel each other; the second is moved by 2e-6 of its size (with its conjugate),
    which changes the response by about as much.
    """
    numerator = num if isinstance(num, FactoredNumerator) else FactoredNumerator.of(num)
    poles = np.array(np.atleast_2d(poles), dtype=complex)
    lead = np.asarray(lead, dtype=float).reshape(-1)
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    T = 1.0 / fs_hz
    n = poles.shape[1]
    if numerator.degree + output_order > n:
        raise ParameterError(f"a numerator of degree {numerator.degree + output_order} over {n} poles is not proper")
    gaps = poles[:, :, None] - poles[:, None, :]
    gaps[:, np.arange(n), np.arange(n)] = np.inf
    if n > 1 and np.min(np.abs(gaps).min(axis=2) / np.maximum(np.abs(poles), 1e-300)) < 1e-7:
        _separate(poles)
        gaps = poles[:, :, None] - poles[:, None, :]
    gaps[:, np.arange(n), np.arange(n)] = 1.0
    # the strictly proper part's residues are num(p_i) / (lead prod_{j != i} (p_i - p_j)) whether or
    # not the model is biproper (its feed-through D lead prod (s - p_j) vanishes at the poles), and
    # D + G_strict(0) = G(0)
    at_poles = numerator.at(poles) * (poles**output_order if output_order else 1.0)
    r = at_poles / (lead[:, None] * np.prod(gaps, axis=2))
    dc = np.zeros(poles.shape[0]) if output_order else np.real(numerator.at_zero() / (lead * np.prod(-poles, axis=1)))
    steps = np.asarray(delay_s, dtype=float).reshape(-1) * fs_hz
    d = np.floor(steps + 1e-9)
    phi = np.where(steps - d < 1e-9, 0.0, steps - d)
    c = (r / poles) * np.exp(poles * T * (1.0 - phi)[:, None])
    grid = _unit_circle(f, fs_hz)
    H = _partial_fractions(c, -np.expm1(poles * T), grid)
    H *= grid.one_minus_zi[None, :]
    H += dc[:, None]
    if d.min() == d.max():
        H *= grid.lag(d[0] + 1.0)[None, :]
    else:  # a Jacobian's rows share one or two delays
        whole, rows = np.unique(d, return_inverse=True)
        H *= np.stack([grid.lag(k + 1.0) for k in whole])[rows.reshape(-1)]
    if output_order:
        H *= grid.integrator(output_order)[None, :]
    return H


@dataclass(frozen=True)
class FactoredNumerator:
    """Numerators of a batch of models as gain * prod_k c_k(s), each c_k a (B, m_k) array of
    descending coefficients: evaluated at the poles factor by factor, never multiplied out (the
    fits know their numerators as factors: a mode's gain, an antiresonance, a sensor's s^n)."""

    gain: np.ndarray  # (B,)
    factors: tuple = ()

    @classmethod
    def of(cls, coefficients) -> FactoredNumerator:
        """One numerator polynomial per row of ``coefficients`` (B, m + 1), descending."""
        c = np.atleast_2d(np.asarray(coefficients, dtype=float))
        return cls(np.ones(c.shape[0]), (c,))

    @property
    def degree(self) -> int:
        return sum(c.shape[1] - 1 for c in self.factors)

    def at(self, x: np.ndarray) -> np.ndarray:
        """num_b(x_bj) for x of shape (B, n)."""
        y = np.broadcast_to(self.gain[:, None], x.shape).astype(complex)
        for c in self.factors:
            y = y * _polyval_rows(c, x)
        return y

    def at_zero(self) -> np.ndarray:
        """num_b(0), (B,)."""
        out = self.gain.copy()
        for c in self.factors:
            out = out * c[:, -1]
        return out


@dataclass
class _UnitCircle:
    """The powers of z^-1 = e^{-j w T} on one frequency grid that every model evaluated on it uses."""

    wT: np.ndarray
    fs_hz: float
    zi: np.ndarray
    zi2: np.ndarray
    one_minus_zi: np.ndarray
    _lags: dict = field(default_factory=dict)
    _integrators: dict = field(default_factory=dict)

    def lag(self, steps: float) -> np.ndarray:
        """z^-steps."""
        if steps not in self._lags:
            self._lags[steps] = np.exp(-1j * self.wT * steps)
        return self._lags[steps]

    def integrator(self, order: int) -> np.ndarray:
        """(j w)^-order, w in rad/s."""
        if order not in self._integrators:
            self._integrators[order] = 1.0 / (1j * self.wT * self.fs_hz) ** order
        return self._integrators[order]


_CIRCLES: dict = {}  # the fits evaluate thousands of models on one grid


def _unit_circle(f: np.ndarray, fs_hz: float) -> _UnitCircle:
    key = (f.tobytes(), float(fs_hz))
    grid = _CIRCLES.get(key)
    if grid is None:
        wT = 2 * np.pi * f / fs_hz
        zi = np.exp(-1j * wT)
        grid = _UnitCircle(wT=wT, fs_hz=float(fs_hz), zi=zi, zi2=zi * zi, one_minus_zi=-np.expm1(-1j * wT))
        if len(_CIRCLES) > 32:
            _CIRCLES.clear()
        _CIRCLES[key] = grid
    return grid


def _partial_fractions(c: np.ndarray, one_minus_lam: np.ndarray, grid: _UnitCircle) -> np.ndarray:
    """sum_i c_i / (1 - lam_i z^-1) on the grid, (B, N), in place: the fits' hot path. The
    denominator as (1 - z^-1) + z^-1 (1 - lam_i), both parts from expm1: a pole near z = 1 (a
    lightly damped mode at a few Hz) and a low frequency make each small, and 1 - lam z^-1 formed
    directly would lose their digits to cancellation."""
    terms = one_minus_lam[:, :, None] * grid.zi[None, None, :]
    np.add(terms, grid.one_minus_zi[None, None, :], out=terms)
    np.divide(c[:, :, None], terms, out=terms)
    return terms.sum(axis=1)


def _separate(poles: np.ndarray) -> None:
    """Move, in place, the later of two poles closer than 1e-7 of their size (and its conjugate) by 2e-6."""
    n = poles.shape[1]
    if n < 2:
        return
    size = np.maximum(np.abs(poles), 1e-300)
    gaps = np.abs(poles[:, :, None] - poles[:, None, :]) / size[:, :, None]
    gaps[:, np.arange(n), np.arange(n)] = np.inf
    for b in np.flatnonzero(np.min(gaps.reshape(poles.shape[0], -1), axis=1) < 1e-7):
        for _ in range(n):
            g = np.abs(poles[b][:, None] - poles[b][None, :]) / np.abs(poles[b])[:, None]
            np.fill_diagonal(g, np.inf)
            i, j = np.unravel_index(np.argmin(g), g.shape)
            if g[i, j] >= 1e-7:
                break
            k = max(i, j)
            mates = np.flatnonzero(np.abs(poles[b] - np.conj(poles[b][k])) <= 1e-12 * np.abs(poles[b][k]))
            poles[b, [k, *[m for m in mates if m != k]]] *= 1.0 + 2e-6


def _polyval_rows(coefficients: np.ndarray, x: np.ndarray) -> np.ndarray:
    """p_b(x_bj) for each row b of descending ``coefficients`` (B, m) at ``x`` (B, n) (Horner)."""
    y = np.zeros(x.shape, dtype=complex)
    for k in range(coefficients.shape[1]):
        y = y * x + coefficients[:, k:k + 1]
    return y


def _modified_z_response(num, den, f, T, d, phi) -> np.ndarray:
    """z^-(d+1) [D + C Phi(1-phi) (zI - Phi)^-1 Gamma + C Gamma(1-phi)] of the controllable form.

    Gamma(theta) = int_0^{theta T} expm(A s) ds B: the state at a fraction theta of a period after a
    sample. The state-space form holds for any pole set (repeated, at s = 0)."""
    from scipy.signal import tf2ss

    A, B, C, D = tf2ss(num, den)
    n = A.shape[0]
    zi = np.exp(-2j * np.pi * f * T)
    z = 1.0 / zi
    if n == 0:
        return D[0, 0] * zi ** (d + 1) * np.ones_like(f, dtype=complex)
    Ad, Bd = zoh_matrices(A, B, T)
    Ap, Bp = zoh_matrices(A, B, (1.0 - phi) * T)
    lam, V = np.linalg.eig(Ad)
    left = (C @ Ap) @ V
    right = np.linalg.solve(V, Bd)
    inner = np.einsum("pn,fn,nm->f", left, 1.0 / (z[:, None] - lam[None, :]), right)
    return zi ** (d + 1) * (inner + (C @ Bp)[0, 0] + D[0, 0])


def zoh_filter(num, den, fs_hz: float, *, delay_s: float = 0.0, reduced: ReducedModel | None = None,
               chain=None) -> DiscreteFilter:
    """The filter whose response is exactly :func:`zoh_response` (position output): (b, a) of the
    held input through e^{-s tau} G(s) sampled at kT - tau.

    ``b`` starts with the d + 1 zeros of the whole samples (tau = (d + phi) T; one more than d
    because the output is sampled before the input of its own tick acts) and carries the fractional
    part phi in its other coefficients; ``a`` has the poles e^{p_i T} of the device. The result is
    refused when a pole lies on or outside the unit circle (a free mass, an unstable G).

    Notes
    -----
    H(z) = z^-(d+1) [D + C Phi_(1-phi) adj(zI - Phi) Gamma / det(zI - Phi) + C Gamma_(1-phi) + D]
    in the controllable form, written over the common denominator det(I - Phi z^-1) (whose
    coefficients are those of ``numpy.poly(Phi)``); the numerator's coefficients come from
    evaluating the response at n + 1 points and solving the Vandermonde system, which is exact for
    the polynomial of degree n it is.

    Examples
    --------
    >>> import numpy as np
    >>> from sysid.sampled import zoh_filter, zoh_response
    >>> filt = zoh_filter([1.0], [0.1, 2.0, 2e4], 5000.0, delay_s=0.00123)
    >>> f = np.array([5.0, 71.0, 300.0])
    >>> bool(np.allclose(filt.response(f), zoh_response([1.0], [0.1, 2.0, 2e4], f, 5000.0, delay_s=0.00123)))
    True
    >>> int(np.flatnonzero(filt.b)[0])  # 6.15 samples: d = 6, so 7 leading zeros
    7
    """
    from scipy.signal import tf2ss

    fs_hz = check_rate(fs_hz)
    if not (np.isfinite(delay_s) and delay_s >= 0):
        raise ParameterError(f"delay_s = {delay_s!r} must be finite and >= 0")
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    poles = np.roots(den)
    trimmed = np.trim_zeros(num, "f")
    if trimmed.size and _distinct_nonzero(poles):
        b, a = zoh_coefficients(FactoredNumerator.of(trimmed[None, :]), poles, den[0], fs_hz, delay_s)
        return DiscreteFilter(b, a, fs_hz, method="zoh", reduced=reduced, chain=chain)
    T = 1.0 / fs_hz
    steps = delay_s * fs_hz
    d = int(np.floor(steps + 1e-9))
    phi = max(steps - d, 0.0) if steps - d >= 1e-9 else 0.0
    A, B, C, D = tf2ss(num, den)
    n = A.shape[0]
    Ad, Bd = zoh_matrices(A, B, T)
    Ap, Bp = zoh_matrices(A, B, (1.0 - phi) * T)
    a = np.real(np.poly(Ad)) if n else np.array([1.0])
    # numerator N(q) (degree n in q = z^-1) of H(z) z^(d+1) a(q): sample it where it is cheap to evaluate
    q = np.exp(2j * np.pi * np.arange(n + 1) / (n + 1)) * 0.5
    zq = 1.0 / q
    if n:
        resolvent = np.array([np.linalg.solve(zz * np.eye(n) - Ad, Bd)[:, 0] for zz in zq])
        inner = (C @ Ap) @ resolvent.T
        values = (inner[0] + (C @ Bp)[0, 0] + D[0, 0]) * np.polyval(a[::-1], q)
    else:
        values = np.full(1, D[0, 0], dtype=complex)
    coeffs = np.real(np.linalg.solve(np.vander(q, n + 1, increasing=True), values))
    if phi == 0.0 and n and D[0, 0] == 0.0:
        # a whole number of samples of a strictly proper G: the q^n term is the fraction's, zero
        # (to rounding)
        coeffs = coeffs[:n]
    b = np.concatenate([np.zeros(d + 1), coeffs])
    a = np.concatenate([a, np.zeros(b.size - a.size)])
    return DiscreteFilter(b, a, fs_hz, method="zoh", reduced=reduced, chain=chain)


def _distinct_nonzero(poles: np.ndarray) -> bool:
    """No pole at s = 0 and no two poles closer than 1e-6 of their size (the residue form holds)."""
    if poles.size == 0:
        return False
    scale = max(float(np.max(np.abs(poles))), 1.0)
    gaps = np.abs(poles[:, None] - poles[None, :]) + np.eye(poles.size) * np.inf
    return bool(np.min(np.abs(poles)) > 1e-9 * scale and np.min(gaps) > 1e-6 * scale)


def zoh_coefficients(numerator: FactoredNumerator, poles, lead: float, fs_hz: float,
                     delay_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of :func:`zoh_filter` from the model's poles (distinct, none at s = 0) and numerator.

    Notes
    -----
    The residue form of :func:`modified_z_from_poles` with q = z^-1 and tau = (d + phi) T,

        H = q^(d+1) [ G(0) + (1 - q) sum_i c_i / (1 - lam_i q) ],   c_i = (r_i / p_i) lam_i^(1 - phi),

    over the common denominator a(q) = prod_i (1 - lam_i q):
    b(q) = q^(d+1) [ G(0) a(q) + (1 - q) sum_i c_i prod_{j != i} (1 - lam_j q) ], products of factors
    of |lam| < 1 only, never a polynomial expanded in s (whose roots a 6th-order chain loses to 1e-7).
    """
    # in extended precision (x87's 64-bit mantissa where the platform has it): the residues' sum
    # cancels by as much as the filter's zeros lie near z = 1, and b holds what is left
    p = np.asarray(poles, dtype=np.clongdouble).ravel()
    n = p.size
    T = np.longdouble(1.0) / np.longdouble(fs_hz)
    steps = delay_s * fs_hz
    d = int(np.floor(steps + 1e-9))
    phi = np.longdouble(max(steps - d, 0.0) if steps - d >= 1e-9 else 0.0)
    gaps = p[:, None] - p[None, :]
    gaps[np.arange(n), np.arange(n)] = 1.0
    at_poles = np.ones(n, dtype=np.clongdouble) * np.longdouble(numerator.gain[0])
    at_zero = np.longdouble(numerator.gain[0])
    for factor in numerator.factors:
        coefficients = np.asarray(factor[0], dtype=np.longdouble)
        at_poles = at_poles * np.polyval(coefficients, p)
        at_zero = at_zero * coefficients[-1]
    r = at_poles / (np.longdouble(lead) * np.prod(gaps, axis=1))
    g0 = at_zero / (np.longdouble(lead) * np.prod(-p))
    lam = np.exp(p * T)
    c = (r / p) * np.exp(p * T * (1 - phi))

    def product(roots) -> np.ndarray:  # prod (1 - lam q), ascending powers of q
        out = np.ones(1, dtype=np.clongdouble)
        for x in roots:
            out = np.convolve(out, np.array([1.0, -x], dtype=np.clongdouble))
        return out

    a = product(lam)
    inner = np.zeros(n, dtype=np.clongdouble)
    for i in range(n):
        inner += c[i] * product(np.delete(lam, i))
    zero = np.zeros(1, dtype=np.clongdouble)
    bracket = np.real(g0 * a + np.concatenate([inner, zero]) - np.concatenate([zero, inner])).astype(float)
    a = np.real(a).astype(float)
    if phi == 0.0 and numerator.degree < n:
        bracket = bracket[:n]  # the q^n term of a strictly proper G at whole samples: zero to rounding
    b = np.concatenate([np.zeros(d + 1), bracket])
    return b, np.concatenate([a, np.zeros(b.size - a.size)])


# ---------------------------------------------------------------------------------------- Tustin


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
    The map s = c (z - 1)/(z + 1) sends z = e^{jwT} to s_w = j c tan(wT/2) (:func:`tustin_s`), so the
    filter's response is H(s_w), evaluated here directly with the same c as :func:`tustin` (2 fs, or
    w0 / tan(w0 T/2) prewarped): the numbers of ``filter_response(*tustin(...), f, fs)`` to rounding,
    without the coefficients.
    """
    s = tustin_s(f_hz, fs_hz, prewarp_hz=prewarp_hz)
    return np.asarray(_horner(num, s) / _horner(den, s))


def tustin_s(f_hz, fs_hz: float, *, prewarp_hz: float | None = None) -> np.ndarray:
    """s_w = j c tan(pi f / fs): where the continuous H(s) equals :func:`tustin`'s filter at e^{j 2 pi f/fs}.

    The fits and the loop tuning evaluate thousands of candidate models on fixed frequencies: they
    compute these points once and evaluate each model at them (``ReducedModel.at``).
    """
    fs_hz = check_rate(fs_hz)
    scale = _tustin_scale(fs_hz, check_prewarp(prewarp_hz, fs_hz))
    return 1j * scale * np.tan(np.pi * np.asarray(f_hz, dtype=float) / fs_hz)


def _horner(coefficients, s):
    """p(s) for coefficients in descending powers, ((p0 s + p1) s + p2) ...: ``numpy.polyval`` without
    its zero start."""
    c = np.asarray(coefficients, dtype=float).ravel().tolist()
    y = c[0]
    for v in c[1:]:
        y = y * s + v
    return y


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


# ------------------------------------------------------------------------------- discrete filters


def z_at(f_hz, fs_hz: float) -> np.ndarray:
    """z = exp(j 2 pi f / fs) at the frequencies ``f_hz``."""
    return np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) / fs_hz)


def filter_response(b, a, f_hz, fs_hz: float) -> np.ndarray:
    """Response b(z^-1)/a(z^-1) at z = exp(j 2 pi f / fs) of a filter in powers of z^-1
    (``scipy.signal.lfilter``'s convention)."""
    zi = 1.0 / z_at(np.atleast_1d(f_hz), fs_hz)  # z^-1
    b = np.asarray(b, dtype=float)
    a = np.asarray(a, dtype=float)
    return np.polyval(b[::-1], zi) / np.polyval(a[::-1], zi)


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


def tdf2_step(b: Sequence[float], a: Sequence[float], z: list[float], x: float) -> float:
    """One transposed-direct-form-II step (scipy.signal.lfilter's order of operations); updates z.

    Notes
    -----
    With n = len(z) = len(a) - 1 and a[0] = 1::

        y      = z[0] + b[0] x
        z[i]   = z[i+1] + b[i+1] x - a[i+1] y   (i = 0 .. n-2)
        z[n-1] = b[n] x - a[n] y

    the recursion ``lfilter`` and the generated C header run, so the three agree to the last bit.
    """
    y = z[0] + b[0] * x if z else b[0] * x
    n = len(z)
    for i in range(n - 1):
        z[i] = z[i + 1] + b[i + 1] * x - a[i + 1] * y
    if n:
        z[n - 1] = b[n] * x - a[n] * y
    return y


def lfilter_float32(b, a, x) -> np.ndarray:
    """The filter run in single precision, as the C header with ``float`` runs it: :func:`tdf2_step`'s
    recursion with every coefficient, input, state and product rounded to IEEE float32.

    Notes
    -----
    Each state update is (s[i+1] + x b[i+1]) - y a[i+1], left to right, in float32 (C's evaluation
    with ``FLT_EVAL_METHOD == 0``, e.g. SSE on x86-64, and no contraction into fused multiply-adds,
    which ``-std=c99`` leaves off in GCC). Vectorised over the state, one Python step per sample.
    """
    f32 = np.float32
    b32 = np.asarray(b, dtype=f32)
    a32 = np.asarray(a, dtype=f32)
    x32 = np.asarray(x, dtype=f32).ravel()
    n = b32.size - 1
    y = np.empty(x32.size, dtype=f32)
    z = np.zeros(max(n, 1), dtype=f32)
    bm, am = b32[1:n], a32[1:n]
    bn, an = b32[n], a32[n]
    b0 = b32[0]
    for k, xk in enumerate(x32):
        yk = f32(z[0] + b0 * xk) if n else f32(b0 * xk)
        if n > 1:
            z[:-1] = z[1:] + xk * bm - yk * am
        if n:
            z[n - 1] = xk * bn - yk * an
        y[k] = yk
    return y


def float32_deviation(filt: DiscreteFilter, *, n_samples: int = 100_000, force_rms: float = 1.0,
                      seed: int = 0) -> tuple[float, float]:
    """Worst deviation of the single-precision filter (:func:`lfilter_float32`) from the double one.

    Parameters
    ----------
    filt : DiscreteFilter
    n_samples : int
        Length of the random force sequence [samples].
    force_rms : float
        Its rms (white, Gaussian) in the filter's input unit.
    seed : int
        Of ``numpy.random.default_rng``: the figure is reproducible.

    Returns
    -------
    worst, relative : float
        max |y_float - y_double| in the output's unit, and that over max |y_double|.
    """
    x = force_rms * np.random.default_rng(seed).standard_normal(n_samples)
    y64 = filt.lfilter(np.asarray(x, dtype=np.float32).astype(float))
    dev = float(np.max(np.abs(lfilter_float32(filt.b, filt.a, x).astype(float) - y64)))
    peak = float(np.max(np.abs(y64)))
    return dev, dev / peak if peak > 0 else float("inf")


class DiscreteFilter:
    """A stable discrete filter H(z) = b(z^-1)/a(z^-1): evaluated, or run one sample at a time.

    Parameters
    ----------
    b, a : array_like
        Coefficients in powers of z^-1 (``scipy.signal.lfilter``'s convention); padded to equal
        length and normalised to a[0] = 1. A non-finite coefficient, a[0] = 0 or a pole on or
        outside the unit circle is refused (:func:`check_stable`, :class:`ParameterError`).
    sample_rate_hz : float
        The rate the filter runs at [Hz].
    method : str
        How it was made from a continuous model ("tustin").
    prewarp_hz : float or None
        The Tustin prewarp frequency [Hz], None without.
    reduced : ReducedModel, optional
        The continuous model it discretises, when known.
    chain : sysid.chain.Chain, optional
        The device factors discretised with ``reduced`` (what the filter carries; None: none).

    Notes
    -----
    :meth:`step` runs :func:`tdf2_step` on the filter's delay line, the one mutable part of the
    object (:attr:`state` copies it, :meth:`reset` zeroes it); :meth:`lfilter` filters a whole
    sequence from rest with ``scipy.signal.lfilter`` and leaves the delay line alone. For the
    cancellation filter the input is the applied motor force [N] and the output the predicted
    induced motor position [m].

    Examples
    --------
    >>> from sysid.sampled import DiscreteFilter
    >>> filt = DiscreteFilter([0.5, 0.5], [1.0, 0.0], 1000.0)
    >>> [filt.step(x) for x in (1.0, 0.0, 0.0)]
    [0.5, 0.5, 0.0]
    >>> float(abs(filt.response([0.0])[0]))
    1.0
    """

    def __init__(self, b, a, sample_rate_hz: float, *, method: str = "tustin",
                 prewarp_hz: float | None = None, reduced: ReducedModel | None = None, chain=None):
        b = np.array(b, dtype=float)
        a = np.array(a, dtype=float)
        check_stable(b, a, where="filter")
        if a[0] != 1.0:
            b, a = b / a[0], a / a[0]
        n = max(len(a), len(b))
        self.b = np.concatenate([b, np.zeros(n - len(b))])
        self.a = np.concatenate([a, np.zeros(n - len(a))])
        self.b.flags.writeable = False
        self.a.flags.writeable = False
        self.sample_rate_hz = check_rate(sample_rate_hz, "sample_rate_hz")
        self.method = method
        self.prewarp_hz = None if prewarp_hz is None else float(prewarp_hz)
        self.reduced = reduced
        self.chain = chain
        self._b = [float(v) for v in self.b]
        self._a = [float(v) for v in self.a]
        self._s = [0.0] * (n - 1)

    @property
    def ba(self) -> tuple[np.ndarray, np.ndarray]:
        """(b, a), e.g. for ``Compensation(cancel_ba=...)``."""
        return self.b, self.a

    @property
    def order(self) -> int:
        return len(self.a) - 1

    @property
    def state(self) -> np.ndarray:
        """A copy of the delay line (length :attr:`order`)."""
        return np.array(self._s)

    def poles(self) -> np.ndarray:
        return np.roots(self.a)

    def response(self, f_hz) -> np.ndarray:
        """H(e^{j 2 pi f / fs}) at the frequencies ``f_hz`` (:func:`filter_response`)."""
        return filter_response(self.b, self.a, f_hz, self.sample_rate_hz)

    def reset(self) -> None:
        """Zero the delay line (the filter at rest)."""
        self._s = [0.0] * self.order

    def step(self, x: float) -> float:
        """Advance one sample: the output for the input ``x`` (:func:`tdf2_step`)."""
        return tdf2_step(self._b, self._a, self._s, float(x))

    def lfilter(self, x) -> np.ndarray:
        """Filter a whole sequence (last axis) from rest: ``scipy.signal.lfilter(b, a, x)``."""
        from scipy.signal import lfilter

        return lfilter(self.b, self.a, np.asarray(x, dtype=float), axis=-1)

    @property
    def delay_s(self) -> float:
        """The delay the filter carries [s] (:attr:`chain`'s; 0 without)."""
        return 0.0 if self.chain is None else self.chain.delay_s

    def to_control(self):
        """The filter as a python-control ``TransferFunction`` in z with ``dt = 1/sample_rate_hz``.

        python-control is optional (not a dependency of teleid).

        Raises
        ------
        MissingDependencyError
            python-control is not installed; the message says ``pip install control`` (also an
            ImportError).

        Notes
        -----
        b and a have equal length n + 1, so b(z^-1)/a(z^-1) = (b0 z^n + ... + bn)/(a0 z^n + ... + an):
        the same coefficient lists in python-control's descending powers of z.
        """
        try:
            import control
        except ImportError as exc:
            from sysid.errors import MissingDependencyError

            raise MissingDependencyError("DiscreteFilter.to_control needs python-control, which teleid does "
                                         "not install: pip install control") from exc
        return control.TransferFunction(self.b.tolist(), self.a.tolist(), 1.0 / self.sample_rate_hz)

    def __repr__(self) -> str:
        return (f"DiscreteFilter(b={self._b!r}, a={self._a!r}, sample_rate_hz={self.sample_rate_hz!r}, "
                f"method={self.method!r}, prewarp_hz={self.prewarp_hz!r})")
