"""Leakage and transient removal for the ETFE of a non-periodic record (paper Sec. 5).

For a linear system at rest at the start the DFT of a record that ends mid-motion is exactly

    X(k) = G(z_k) F(k) + T(z_k),   T(z) = -sum_{j>=0} x_free[N + j] z^-j,   z_k = exp(j 2 pi k/N)

(Pintelon & Schoukens, System Identification, 2nd ed., Sec. 2.6, 7.2), T smooth and large, while a
sweep's spectrum turns by 2 pi tau(f)/T_rec per bin. (1) The line through the end points is
subtracted; (2) the rest of T is estimated bin by bin by the local rational method (McKelvey &
Guerin, IFAC SYSID 2012), X(k+r) D(r) = N(r) F(k+r) + M(r) on 2R+1 bins, T(k) ~ M(0), where the
window separates the two; (3) elsewhere the cubic that also matches the end slopes is removed.
On a noise-free paper protocol the error falls from hundreds of % to at most 1.3 % over 1-150 Hz.
"""

from __future__ import annotations

from math import comb

import numpy as np

__all__ = ["LRM_ALL_BINS", "LRM_DEGREE", "LRM_HALF_WIDTH", "LRM_RELATIVE_STEP", "SEPARABLE_RHO", "end_slopes",
           "hermite_minus_line_spectrum", "line_removed_spectrum", "local_rational_transient", "power_sums",
           "remove_hermite", "remove_line", "transient_corrected"]

LRM_HALF_WIDTH = 6  # R: 13 bins per local window, 8 complex unknowns (N, D of degree 2, M of 1)
LRM_DEGREE = 2
SEPARABLE_RHO = (0.4, 0.6)  # local-model transient weight 0 below, 1 above (local_rational_transient)
LRM_ALL_BINS = 1000  # up to this many bins the transient is estimated at every bin ...
LRM_RELATIVE_STEP = 1.0 / 500  # ... beyond, at centres k (1 + 1/500)^i apart, interpolated between


def remove_line(x: np.ndarray) -> np.ndarray:
    """Subtract the straight line joining the first and last samples (rows are records)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    ramp = np.arange(n) / (n - 1)
    return x - x[..., :1] - (x[..., -1:] - x[..., :1]) * ramp


def end_slopes(x: np.ndarray, fs_hz: float, *, window: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Slopes [unit/s] at each record's ends, from quadratic fits over ``window`` samples (default 2 ms)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    w = window or max(8, int(round(0.002 * fs_hz)))
    w = min(w, x.shape[-1] // 4)
    t = np.arange(w) / fs_hz
    V = np.vander(t, 3)  # columns t^2, t, 1
    pinv = np.linalg.pinv(V)
    start = (pinv @ x[:, :w].T)[1]  # slope at t = 0
    c = pinv @ x[:, -w:].T
    end = 2 * c[0] * t[-1] + c[1]  # slope at the last sample
    return start, end


def remove_hermite(x: np.ndarray, fs_hz: float) -> np.ndarray:
    """Subtract the cubic joining the records' end points with their end slopes."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n = x.shape[-1]
    s = np.arange(n) / (n - 1)
    dur = (n - 1) / fs_hz
    v0, v1 = end_slopes(x, fs_hz)
    dx = (x[:, -1] - x[:, 0])[:, None]
    h01 = 3 * s**2 - 2 * s**3  # 0 -> 1, flat at both ends
    h10 = s**3 - 2 * s**2 + s  # slope 1 at the start
    h11 = s**3 - s**2  # slope 1 at the end
    trend = dx * h01 + dur * (v0[:, None] * h10 + v1[:, None] * h11)
    return x - x[:, :1] - trend


def local_rational_transient(X: np.ndarray, U: np.ndarray, *, half_width: int = LRM_HALF_WIDTH,
                             degree: int = LRM_DEGREE, transient_degree: int = 1,
                             chunk: int = 20000, with_weight: bool = False, at=None):
    """T(k) in X(k) = G F(k) + T(k) by the local rational method: X D(r) = N(r) U + M(r) on the bins
    k + r, |r| <= R, in least squares, T(k) = M(0), weighted by how well the window separates G U from
    T, i.e. how far U is from a degree-2 polynomial (relative residual rho: weight 0 below 0.4, 1
    above 0.6; (0.6, 0.8) halves noise blow-ups but leaves 2.5 % errors on noise-free records)."""
    nb = X.size
    R = half_width
    w = 2 * R + 1
    k = np.arange(nb) if at is None else np.asarray(at, dtype=int)
    if nb < w:
        zero = np.zeros(k.size, dtype=complex)
        return (zero, np.zeros(k.size)) if with_weight else zero
    start = np.clip(k - R, 0, nb - w)
    offs = np.arange(w)
    # Residual projector of a degree-2 polynomial fit for each position of k in its window.
    projectors = []
    for j in range(w):
        Pj = ((offs - j) / R)[:, None] ** np.arange(degree + 1)[None, :]
        projectors.append(np.eye(w) - Pj @ np.linalg.pinv(Pj))
    proj = np.array(projectors)
    out = np.empty(k.size, dtype=complex)
    weight = np.empty(k.size)
    for c0 in range(0, k.size, chunk):
        kk = k[c0:c0 + chunk]
        pos = kk - start[c0:c0 + chunk]
        idx = start[c0:c0 + chunk, None] + offs[None, :]
        r = (idx - kk[:, None]) / R  # (b, w)
        P = r[:, :, None] ** np.arange(degree + 1)[None, None, :]  # (b, w, d+1)
        Pm = P[:, :, : transient_degree + 1]
        Uw, Xw = U[idx], X[idx]
        K = np.concatenate([Uw[:, :, None] * P, Pm.astype(complex), -Xw[:, :, None] * P[:, :, 1:]], axis=2)
        scale = np.linalg.norm(K, axis=1, keepdims=True)
        scale[scale == 0] = 1.0
        Q, Rm = np.linalg.qr(K / scale)
        diag = np.abs(np.diagonal(Rm, axis1=1, axis2=2))
        ok = diag.min(axis=1) > 1e-12 * np.maximum(diag.max(axis=1), 1e-300)
        Rm[~ok] = np.eye(Rm.shape[1])  # rank-deficient window (no input): no transient estimate
        rhs = np.einsum("bji,bj->bi", Q.conj(), Xw)
        theta = np.linalg.solve(Rm, rhs[..., None])[..., 0] / scale[:, 0, :]
        T = np.where(ok, theta[:, degree + 1], 0.0)  # M(0)
        resid = np.einsum("bij,bj->bi", proj[pos], Uw)
        norm = np.linalg.norm(Uw, axis=1)
        rho = np.linalg.norm(resid, axis=1) / np.where(norm > 0, norm, 1.0)
        weight[c0:c0 + chunk] = np.clip((rho - SEPARABLE_RHO[0]) / (SEPARABLE_RHO[1] - SEPARABLE_RHO[0]), 0.0, 1.0)
        out[c0:c0 + chunk] = T * weight[c0:c0 + chunk]
    return (out, weight) if with_weight else out


def power_sums(n: int, k: np.ndarray, degree: int) -> list[np.ndarray]:
    """S_p(k) = sum_{i<n} (i/(n-1))^p w^i, w = exp(-j 2 pi k/n), p = 0..degree (k != 0), exactly: S_0 = 0,
    S_p = (-sum_{q<p} C(p,q) (-h)^{p-q} S_q + (-h)^p - 1) / (1 - w), h = 1/(n-1)."""
    h = 1.0 / (n - 1)
    inv = 1.0 / (1.0 - np.exp(-2j * np.pi * np.asarray(k, dtype=float) / n))
    S = [np.zeros(np.size(k), dtype=complex)]
    for p in range(1, degree + 1):
        acc = sum(comb(p, q) * (-h) ** (p - q) * S[q] for q in range(p))
        S.append(((-h) ** p - 1.0 - acc) * inv)
    return S


def line_removed_spectrum(x: np.ndarray, nb: int, lo: int, hi: int, spectrum=None, sums=None) -> np.ndarray:
    """DFT of :func:`remove_line` (x) at bins lo+1 .. hi, DFT(x) - (x[-1] - x[0]) S_1, without the copy."""
    n = x.size
    X = (np.fft.rfft(x)[1:] if spectrum is None else spectrum)[lo:hi]
    k = np.arange(lo + 1, hi + 1)
    S = power_sums(n, k, 1) if sums is None else sums
    return X - (x[-1] - x[0]) * S[1]


def hermite_minus_line_spectrum(x: np.ndarray, fs_hz: float, lo: int, hi: int, sums=None) -> np.ndarray:
    """DFT of remove_hermite(x) - remove_line(x) at bins lo+1 .. hi: sum_p c_p S_p(k), c1 = dx - dur v0,
    c2 = -3 dx + dur (2 v0 + v1), c3 = 2 dx - dur (v0 + v1)."""
    n = x.size
    dur = (n - 1) / fs_hz
    v0, v1 = (float(v[0]) for v in end_slopes(x[None, :], fs_hz))
    dx = float(x[-1] - x[0])
    c = (0.0, dx - dur * v0, -3 * dx + dur * (2 * v0 + v1), 2 * dx - dur * (v0 + v1))
    S = power_sums(n, np.arange(lo + 1, hi + 1), 3) if sums is None else sums
    return c[1] * S[1] + c[2] * S[2] + c[3] * S[3]


def _lrm_centres(nbw: int, first_bin: int) -> np.ndarray | None:
    """Window centres: None (every bin) up to LRM_ALL_BINS, else bins k LRM_RELATIVE_STEP apart."""
    if nbw <= LRM_ALL_BINS:
        return None
    out, i = [], 0
    while i < nbw:
        out.append(i)
        i += max(1, int((first_bin + i) * LRM_RELATIVE_STEP))
    if out[-1] != nbw - 1:
        out.append(nbw - 1)
    return np.array(out)


def transient_corrected(x: np.ndarray, xh: np.ndarray, u: np.ndarray, first_bin: int):
    """X - T_hat and the separability weight (beyond LRM_ALL_BINS bins, solved 0.2 % apart)."""
    at = _lrm_centres(x.size, first_bin)
    T, w_sep = local_rational_transient(x, u, with_weight=True, at=at)
    Th = local_rational_transient(xh, u, at=at)
    if at is not None:
        allk = np.arange(x.size)

        def interp(v):
            return np.interp(allk, at, v.real) + 1j * np.interp(allk, at, v.imag)

        T, Th, w_sep = interp(T), interp(Th), np.interp(allk, at, w_sep)
    # Separable bins: line + local rational transient; elsewhere (the top of a sweep) the
    # end-slope cubic removes the next term of the leakage the local model cannot see.
    return w_sep * (x - T) + (1.0 - w_sep) * (xh - Th), w_sep
