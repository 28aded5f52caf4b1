"""Empirical transfer function estimates (ETFE) from force -> motion logs (paper Sec. 5).

The default is the paper's estimator: per trial, the DFT of the position divided by the DFT of the
force; the trials averaged in the complex domain; magnitude and phase smoothed with a boxcar of
``smooth`` bins. Two things are added because the paper's protocol needs them:

Leakage of the non-periodic record (``leakage="transient"``, the default)
    The paper's sweep ends at 0.1 Hz with the master still moving, so the record is not a period of
    a steady state. For a linear system started at rest, the DFT of the record over bins k is exactly

        X(k) = G(z_k) F(k) + T(z_k),   T(z) = -sum_{j>=0} x_free[N + j] z^-j,   z_k = exp(j 2 pi k/N),

    where x_free is the free response that the record's final state would have produced after the
    end (its "tail"; Pintelon & Schoukens, System Identification, 2nd ed., Sec. 2.6 and 7.2). T is a
    rational function of z with the system's poles: smooth in frequency, and large (its leading term
    is the end-point jump x[N-1] - x[0] divided by 1 - z^-1), so the plain ratio X/F is swamped by it
    above ~10 Hz where F and G are small. The sweep's own spectrum is not smooth in the same way: its
    phase turns by 2 pi tau(f)/T_rec per bin (tau = the time the sweep passes f), so G F and T can be
    told apart locally. We therefore

    1. subtract from the response the straight line through its end points, which removes the jump
       (the 1/(1 - z^-1) term, the bulk of T) and leaves a continuous periodic extension;
    2. estimate what is left of T bin by bin with the local rational method (McKelvey & Guerin,
       IFAC SYSID 2012; the LPM of Pintelon et al., MSSP 2010, with a local denominator so that it
       follows lightly damped modes): on the 2R+1 bins around k, X(k+r) D(r) = N(r) F(k+r) + M(r)
       with polynomials N, D of degree 2 and M of degree 1 in r (D(0) = 1), solved by linear
       least squares; T(k) ~ M(0), applied only where the window can separate the two (see
       :func:`local_rational_transient`; near the start of a sweep it cannot). Beyond
       LRM_ALL_BINS kept bins (long records) it is solved at centres 0.2 % of frequency apart
       and interpolated (:func:`_transient_corrected`: T is smooth on that scale);
    3. where the local model cannot separate the two, use instead the record with the cubic that
       also matches its end slopes removed (:func:`remove_hermite`: the slope jump's term
       T/(1 - z^-1)^2, which dominates there for a device still coasting at the end);
    4. form the paper's ratio (X(k) - T_hat(k)) / F(k) per trial.

    On a noise-free simulated log of the paper protocol this brings the error of the unsmoothed
    estimate from hundreds of % to at most 1.3 % between 1 and 150 Hz (tests/test_etfe.py); the
    steps change nothing for a record that already settles (T ~ 0). ``leakage="line"`` does
    step 1 only, ``"none"`` the paper's bare ratio.

Periodic excitation (``periodic="auto"``)
    When the force repeats with a period P (whole periods of a multisine), the segment of whole
    periods is found, the first period is dropped as the settling transient, and every remaining
    period is treated as one record (steady state: no leakage, no transient removal). The
    periods must cover at least 80 % of every trial (:func:`detect_period` says why); they are
    taken as views, ``trial[s:s + m P].reshape(m, P)``, never copied.

Bins are kept where the input has energy: mean |F(k)|^2 at least ``min_input_fraction`` of its
maximum (MATLAB's etfe likewise reports only where the input spectrum is not negligible). With
``leakage="transient"``, bins below the lowest one where the local model separates the response
from the transient in every record are dropped too: there the input is smooth in frequency (the
last half-cycles of a long sweep act as a pulse whose spectrum is flat below the sweep's end
frequency), the transient is largest, and nothing removes it (a 1800 s sweep to 0.1 Hz gave errors
of 100-10^4 % below 0.1 Hz and 8 % at 0.1-0.2 Hz, where the spread over identical trials claimed
1-5 %). On the paper's 3 s records every bin is separable (nothing is dropped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError, ParameterError

ESTIMATORS = ("etfe", "h1")
LEAKAGE_METHODS = ("transient", "line", "none")
LRM_HALF_WIDTH = 6  # R: 13 bins per local window, 8 complex unknowns (N, D of degree 2, M of 1)
LRM_DEGREE = 2
SEPARABLE_RHO = (0.4, 0.6)  # local-model transient weight 0 below, 1 above (local_rational_transient)
MIN_PERIODS = 3  # auto-detected periodic segments: one dropped as transient, >= 2 averaged
MIN_PERIOD_SAMPLES = 32
PERIODIC_TOLERANCE = 0.02  # |F[k+P] - F[k]| relative to the force's peak, over the segment
# Whole periods must cover at least this fraction of the record (detect_period: a lead-in of up to
# a fifth of the record, e.g. idle samples before a multisine starts, is allowed; local coincidences
# of a slow sweep covered 0.1-0.7 % of a 30-minute record).
MIN_PERIODIC_COVERAGE = 0.8
# A shorter periodic segment is accepted only when it is broadband, like one multisine section of a
# longer test record (Silverbox's Schroeder section: 10 periods, 8.6 % of the file). A slow sweep
# agrees with itself one cycle later too, but that "period" holds a single sinusoid; requiring
# many excited harmonics tells the two apart.
MIN_PARTIAL_COVERAGE = 0.05
MIN_PARTIAL_HARMONICS = 8  # harmonics of the period within 20 dB of its strongest one
DETECT_PREFIX_SAMPLES = 2**20  # candidate periods come from the autocorrelation of this prefix
LRM_ALL_BINS = 20000  # up to this many bins the transient is estimated at every bin ...
LRM_RELATIVE_STEP = 1.0 / 500  # ... beyond, at centres k (1 + 1/500)^i apart, interpolated between


@dataclass(frozen=True)
class FrequencyResponse:
    """An empirical frequency response of motion per force, converted to position.

    Attributes
    ----------
    f_hz : (n,) float
        Bin frequencies kept [Hz] (input energy above the threshold, DC and Nyquist excluded).
    response : (n,) complex
        Smoothed estimate [m/N]: ``magnitude * exp(1j * phase)``.
    magnitude, phase : (n,) float
        Smoothed magnitude [m/N] and unwrapped phase [rad].
    uncertainty : (n,) float
        1-sigma standard error of ``raw_response`` [m/N] (spread over records; see :func:`etfe`).
    coherence : (n,) float
        Ordinary coherence over records and smoothing window (NaN where one record and one bin).
    raw_response : (n,) complex
        The unsmoothed complex mean over records (what :mod:`sysid.fit` fits).
    input_power : (n,) float
        Mean |F(k)|^2 over records [N^2], unscaled DFT.
    n_trials : int
        Records averaged (trials times periods).
    """

    f_hz: np.ndarray
    response: np.ndarray
    magnitude: np.ndarray
    phase: np.ndarray
    uncertainty: np.ndarray
    coherence: np.ndarray
    raw_response: np.ndarray
    input_power: np.ndarray
    n_trials: int
    sample_rate_hz: float
    estimator: str = "etfe"
    smooth_bins: int = 1
    log_smooth: bool = False
    leakage: str = "transient"
    n_periods: int = 0  # periods per trial averaged (0: not periodic)
    period_samples: int = 0
    output_kind: str = "position"
    record_samples: int = 0  # samples per averaged record (bin spacing fs/record_samples)
    intersample: str = "zoh"  # "zoh": force held by a DAC (teleid logs); "bl": both sampled, band-limited

    @property
    def df_hz(self) -> float:
        """Bin spacing [Hz]."""
        return self.sample_rate_hz / self.record_samples


# ----------------------------------------------------------------------------------- helpers


def boxcar(values: np.ndarray, half_widths) -> np.ndarray:
    """Centred moving average with per-sample half widths, shrinking at the ends (no padding)."""
    v = np.asarray(values)
    n = v.size
    h = np.broadcast_to(np.asarray(half_widths, dtype=int), (n,))
    c = np.concatenate([[0], np.cumsum(v)])
    i = np.arange(n)
    lo = np.clip(i - h, 0, n)
    hi = np.clip(i + h + 1, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)


def _half_widths(f_hz: np.ndarray, smooth: int, log_smooth: bool) -> np.ndarray:
    if not log_smooth:
        return np.full(f_hz.size, (smooth - 1) // 2)
    # Constant relative bandwidth: the window spans f (1 +- smooth/200), i.e. smooth % of f.
    df = np.median(np.diff(f_hz)) if f_hz.size > 1 else 1.0
    return np.maximum(0, np.round(f_hz * smooth / 200.0 / df)).astype(int)


def remove_line(x: np.ndarray) -> np.ndarray:
    """Subtract the straight line joining the first and last samples (rows are records)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    ramp = np.arange(n) / (n - 1)
    return x - x[..., :1] - (x[..., -1:] - x[..., :1]) * ramp


def end_slopes(x: np.ndarray, fs_hz: float, *, window: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Slopes [unit/s] at the first and last sample of each record, from quadratic least-squares
    fits over ``window`` samples at each end (default 2 ms, at least 8 samples)."""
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
    """Subtract the cubic that joins the records' end points with their end slopes.

    After it the periodic extension of each record is continuous in value and slope, so the two
    leading terms of the leakage, jump/(1 - z^-1) and slope jump T/(1 - z^-1)^2, are gone (the
    second matters for a free mass still coasting at the end of the record).
    """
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
    """Estimate the transient T(k) in X(k) = G F(k) + T(k) by the local rational method.

    On the bins k + r, |r| <= R (windows shifted inwards at the ends), solve in least squares
    X D(r) = N(r) U + M(r) with N, D polynomials of ``degree`` and M of ``transient_degree`` in r/R
    and D(0) = 1. T(k) = M(0), weighted by how well the window separates G U from T: the two are
    told apart only where U is not itself close to a low-order polynomial over the window (a sweep
    turns too slowly near its start), so with rho = the relative residual of U after a degree-2
    polynomial fit over the window, the estimate is applied in full for rho >= 0.6, not at all for
    rho <= 0.4 and linearly in between (``SEPARABLE_RHO``; a stricter (0.6, 0.8) halves the noise
    blow-ups near 100 Hz on noisy sweeps but leaves 2.5 % errors on noise-free cancelled records) (``with_weight=True`` also returns that weight; the caller
    falls back to the end-slope cubic where it is below 1). ``at`` (bin indices) evaluates only
    those window centres; the result then has one value per entry of ``at``.
    """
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
    proj = []
    for j in range(w):
        Pj = ((offs - j) / R)[:, None] ** np.arange(degree + 1)[None, :]
        proj.append(np.eye(w) - Pj @ np.linalg.pinv(Pj))
    proj = np.array(proj)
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


def _power_sums(n: int, k: np.ndarray, degree: int) -> list[np.ndarray]:
    """S_p(k) = sum_{i<n} (i/(n-1))^p w^i, w = exp(-j 2 pi k/n), for p = 0..degree (bins k != 0).

    Notes
    -----
    From (1 - w) S_p = sum_i [u_i^p - u_{i-1}^p] w^i + u_{-1}^p - u_{n-1}^p with u_i = i/(n-1),
    w^n = 1 and u^p - (u - h)^p = -sum_{q<p} C(p,q) u^q (-h)^{p-q}, h = 1/(n-1):
    S_0 = 0 and S_p = (-sum_{q<p} C(p,q) (-h)^{p-q} S_q + (-h)^p - 1) / (1 - w). No cancellation
    beyond the terms' own size, so exact to rounding for records of any length.
    """
    from math import comb

    h = 1.0 / (n - 1)
    inv = 1.0 / (1.0 - np.exp(-2j * np.pi * np.asarray(k, dtype=float) / n))
    S = [np.zeros(np.size(k), dtype=complex)]
    for p in range(1, degree + 1):
        acc = sum(comb(p, q) * (-h) ** (p - q) * S[q] for q in range(p))
        S.append(((-h) ** p - 1.0 - acc) * inv)
    return S


def _line_removed_spectrum(x: np.ndarray, nb: int, lo: int, hi: int, spectrum=None, sums=None) -> np.ndarray:
    """DFT of :func:`remove_line` (x) at bins lo+1 .. hi (index i is bin i + 1), without the copy:
    DFT(x) minus the ramp's DFT (x[-1] - x[0]) S_1 (:func:`_power_sums`; constants leave k != 0).
    ``spectrum``: DFT(x) at bins 1 .. nb if already computed; ``sums``: :func:`_power_sums` of
    these bins (shared by records of one length)."""
    n = x.size
    X = (np.fft.rfft(x)[1:] if spectrum is None else spectrum)[lo:hi]
    k = np.arange(lo + 1, hi + 1)
    S = _power_sums(n, k, 1) if sums is None else sums
    return X - (x[-1] - x[0]) * S[1]


def _hermite_minus_line_spectrum(x: np.ndarray, fs_hz: float, lo: int, hi: int, sums=None) -> np.ndarray:
    """DFT of remove_hermite(x) - remove_line(x) at bins lo+1 .. hi, in closed form.

    The difference is the cubic dx (s - h01) - dur (v0 h10 + v1 h11) in s = i/(n-1) (see
    :func:`remove_hermite`): coefficients c1 = dx - dur v0, c2 = -3 dx + dur (2 v0 + v1),
    c3 = 2 dx - dur (v0 + v1), and its DFT is sum_p c_p S_p(k)."""
    n = x.size
    dur = (n - 1) / fs_hz
    v0, v1 = (float(v[0]) for v in end_slopes(x[None, :], fs_hz))
    dx = float(x[-1] - x[0])
    c = (0.0, dx - dur * v0, -3 * dx + dur * (2 * v0 + v1), 2 * dx - dur * (v0 + v1))
    S = _power_sums(n, np.arange(lo + 1, hi + 1), 3) if sums is None else sums
    return c[1] * S[1] + c[2] * S[2] + c[3] * S[3]


def _lrm_centres(nbw: int, first_bin: int) -> np.ndarray | None:
    """Window centres for the transient of ``nbw`` bins starting at bin ``first_bin``: None (every
    bin) up to LRM_ALL_BINS bins, else every bin k up to 1/LRM_RELATIVE_STEP and then bins about
    k LRM_RELATIVE_STEP apart (the last bin included)."""
    if nbw <= LRM_ALL_BINS:
        return None
    out, i = [], 0
    while i < nbw:
        out.append(i)
        i += max(1, int((first_bin + i) * LRM_RELATIVE_STEP))
    if out[-1] != nbw - 1:
        out.append(nbw - 1)
    return np.array(out)


def _transient_corrected(x: np.ndarray, xh: np.ndarray, u: np.ndarray, first_bin: int):
    """X - T_hat (module docstring, steps 2-3) on one record's bins, and the separability weight.

    T is a rational function of z with the system's poles: over a long record (bin spacing fs/n
    far below the modes' bandwidths) it changes by a small fraction from one bin to the next, so
    beyond LRM_ALL_BINS bins the local model is solved at centres a relative 0.2 % of frequency
    apart (:func:`_lrm_centres`: 0.14 Hz at the default testbed's 72 Hz mode, whose half-power
    half-width is 2.2 Hz) and T, T_h and the separability weight are interpolated linearly
    between them. Shorter records (every fixture) use every bin, as before."""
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


def _periodic_run(f: np.ndarray, period: int, atol: float) -> tuple[int, int]:
    """Longest run of whole periods of ``period`` samples over which every sample of ``f`` agrees
    with the one a period later to ``atol``: ``(start, n_periods)``, n_periods 0 when none."""
    if period <= 0 or f.size <= period:
        return 0, 0
    ok = np.abs(f[period:] - f[:-period]) <= atol  # sample k agrees with k + P
    edges = np.flatnonzero(np.diff(np.concatenate([[False], ok, [False]])))
    if edges.size == 0:
        return 0, 0
    runs = edges[1::2] - edges[::2]
    j = int(np.argmax(runs))
    return int(edges[2 * j]), int(runs[j]) // period + 1  # a run of length L covers L + P samples


def detect_period(force: np.ndarray, *, tolerance: float = PERIODIC_TOLERANCE,
                  min_periods: int = MIN_PERIODS, min_coverage: float = MIN_PERIODIC_COVERAGE,
                  prefix: int = DETECT_PREFIX_SAMPLES) -> tuple[int, int, int]:
    """Find whole periods of a repeating excitation in one record.

    Returns ``(period, start, n_periods)`` of the longest run of at least ``min_periods`` whole
    periods over which |F[k+P] - F[k]| stays below ``tolerance`` times the force's peak at every
    sample, provided those periods cover at least ``min_coverage`` of the record; else
    ``(0, 0, 0)``. Candidate periods are the strongest peaks of the autocorrelation of the first
    ``prefix`` samples (lags from 32 samples to a third of the prefix); the best candidate whose
    run reaches the end of the prefix is then checked, in one pass, over the whole record (a
    30-minute record at 5 kHz: 0.3 s instead of 3.5 s of autocorrelation per trial). Periods
    longer than a third of the prefix (70 s at 5 kHz) are therefore not detected.

    Notes
    -----
    A shorter run (down to ``MIN_PARTIAL_COVERAGE`` of the record) is accepted when one period is
    broadband (at least ``MIN_PARTIAL_HARMONICS`` harmonics within 20 dB of the strongest): a
    multisine section of a longer test record, as in the Silverbox data.

    The coverage rule is what makes the answer mean "this record is periodic": a slow sweep agrees
    with itself one cycle later wherever it changes frequency slowly, so without it a 1800 s log
    sweep was declared periodic with 9 "periods" of 951 samples covering 0.1 % of the record (and
    the ETFE then used that 0.1 %). A periodic excitation is designed to fill the record; 80 %
    leaves room for a lead-in (idle or settling samples before it starts) or a trailing partial
    period, and the samples outside the periods are discarded, so below that the non-periodic
    estimator, which uses every sample, is the better choice anyway. The agreement test is per
    sample over the whole run (every period equals the next to ``tolerance`` of the peak), so a
    candidate is accepted only if the repetition holds throughout, not on average.
    """
    f = np.asarray(force, dtype=float)
    n = f.size
    if n < min_periods * MIN_PERIOD_SAMPLES:
        return 0, 0, 0

    def broadband(start: int, P: int) -> bool:
        seg = f[start:start + P]
        power = np.abs(np.fft.rfft(seg - seg.mean()))[1:] ** 2
        return power.size > 0 and np.count_nonzero(power >= 1e-2 * power.max()) >= MIN_PARTIAL_HARMONICS

    def enough(start: int, P: int, periods: int, total: int) -> bool:
        cover = periods * P
        return cover >= min_coverage * total or (cover >= MIN_PARTIAL_COVERAGE * total and broadband(start, P))

    mean = float(f.mean())
    peak = max(float(f.max()) - mean, mean - float(f.min()))
    if not peak > 0:
        return 0, 0, 0
    atol = tolerance * peak
    head = f[:prefix] - np.mean(f[:prefix])
    m = head.size
    spec = np.fft.rfft(head, 2 * m)
    ac = np.fft.irfft(np.abs(spec) ** 2)[: m // min_periods + 1]
    del spec
    if ac[0] <= 0:
        return 0, 0, 0
    lags = np.arange(ac.size)
    is_peak = np.zeros(ac.size, bool)
    is_peak[1:-1] = (ac[1:-1] > ac[:-2]) & (ac[1:-1] >= ac[2:])
    is_peak &= lags >= MIN_PERIOD_SAMPLES
    cand = lags[is_peak]
    if cand.size == 0:
        return 0, 0, 0
    cand = cand[np.argsort(ac[cand])[::-1][:8]]
    best = (0, 0, 0)
    for P in sorted(int(c) for c in cand):
        s, periods = _periodic_run(head, P, atol)
        # On a cut prefix the run must reach its end (a periodic record goes on beyond it; the
        # coverage is checked over the whole record below); on a whole record, the coverage.
        fills = s + (periods + 1) * P >= m if n > m else enough(s, P, periods, m)
        if periods >= min_periods and fills and periods * P > best[2] * best[0]:
            best = (P, s, periods)
    if best[0] and n > m:  # verify the prefix's candidate over the whole record
        s, periods = _periodic_run(f, best[0], atol)
        best = (best[0], s, periods)
    if best[2] < min_periods or not enough(best[1], best[0], best[2], n):
        return 0, 0, 0
    return best


# ----------------------------------------------------------------------------------- estimator


def etfe(
    force_n,
    output,
    fs_hz: float,
    *,
    output_kind: str = "position",
    estimator: str = "etfe",
    smooth: int = 5,
    log_smooth: bool = False,
    leakage: str = "transient",
    periodic: str | int | None = "auto",
    detrend: bool = False,
    min_input_fraction: float = 1e-4,
    min_records: int = 1,
    intersample: str = "zoh",
) -> FrequencyResponse:
    """Estimate the force -> position frequency response from one or more records.

    Parameters
    ----------
    force_n, output : array (n,) or (n_trials, n), or sequences of equal-length 1-D arrays
        Force [N] (sample k held over [kT, (k+1)T)) and output (position [m], velocity [m/s] or
        acceleration [m/s^2] sampled at kT).
    fs_hz : float
        Sample rate [Hz].
    output_kind : {"position", "velocity", "acceleration"}
        The estimate is converted to position by dividing by (j w)^1 or (j w)^2.
    estimator : {"etfe", "h1"}
        "etfe" (paper): mean over records of X/F, then boxcar of magnitude and phase.
        "h1": sum X F* / sum |F|^2 over records and the smoothing window (cross over auto
        spectrum), magnitude and phase not smoothed again; ``raw_response`` is the same sum over
        records only (per bin).
    smooth : int
        Boxcar width in bins (odd numbers centre the window; 1 = no smoothing).
    log_smooth : bool
        Constant relative bandwidth instead: the window spans f (1 +- smooth/200).
    leakage : {"transient", "line", "none"}
        Handling of the non-periodic record (module docstring).
    periodic : "auto", int or None
        "auto" detects whole periods of the force; an int gives the period in samples; None treats
        each trial as one non-periodic record.
    detrend : bool
        Remove each record's mean force and output first (offset errors, e.g. Silverbox).
    min_input_fraction : float
        Keep bins whose mean input power is at least this fraction of the largest.
    min_records : int
        Refuse fewer records (trials x periods) than this.
    intersample : {"zoh", "bl"}
        How the force behaves between samples, recorded for the fit: "zoh" (held by the DAC over
        the period, the teleid log convention: the ETFE then equals the ZOH-discretised response)
        or "bl" (force and output sampled at the same instants from band-limited signals, as in
        the Silverbox benchmark: the ETFE then equals the continuous response below Nyquist).

    Returns
    -------
    FrequencyResponse

    Notes
    -----
    Uncertainty (of ``raw_response``, per bin): with M >= 2 records the standard error of the
    complex mean, s^2(k) = sum_r |G_r(k) - G(k)|^2 / (M (M - 1)); with one record the spread of
    the raw ratio about its local mean stands in for the spread over records. Because output noise
    is smooth in frequency and the input power P(k) is not, the estimate is regularised as
    sigma^2(k) = <s^2 P>(k) / P(k), <.> a boxcar of at least 5 bins (the error of a ratio is noise
    over input). Coherence:
    |sum X F*|^2 / (sum |X|^2 sum |F|^2), sums over records and window bins.
    """
    if estimator not in ESTIMATORS:
        raise ParameterError(f"estimator {estimator!r} is not one of {', '.join(ESTIMATORS)}")
    if leakage not in LEAKAGE_METHODS:
        raise ParameterError(f"leakage {leakage!r} is not one of {', '.join(LEAKAGE_METHODS)}")
    if output_kind not in ("position", "velocity", "acceleration"):
        raise ParameterError(f"output kind {output_kind!r} is not position, velocity or acceleration")
    if intersample not in ("zoh", "bl"):
        raise ParameterError(f"intersample {intersample!r} is not 'zoh' or 'bl'")
    if not (np.isfinite(fs_hz) and fs_hz > 0):
        raise ParameterError(f"sample rate {fs_hz!r} Hz must be positive and finite")
    if int(smooth) != smooth or smooth < 1:
        raise ParameterError(f"smooth = {smooth!r} bins must be a whole number >= 1")
    smooth = int(smooth)
    # Records stay 1-D views of the caller's arrays (a 30-minute trial is 72 MB): no stacked copy.
    F = _as_records(force_n, "force")
    Y = _as_records(output, "output")
    if len(F) != len(Y) or F[0].size != Y[0].size:
        raise InputError(f"force records have shape {(len(F), F[0].size)} but output records {(len(Y), Y[0].size)}")
    for row in (*F, *Y):
        if not np.all(np.isfinite(row)):
            raise InputError("force and output must be finite (NaN or infinite samples found)")
    if all(np.all(row == row[0]) for row in F):
        raise InputError("the force is constant (zero excitation): nothing to estimate")
    if detrend:  # (a constant only moves the DC bin, which is dropped; kept for the record)
        F = [row - row.mean() for row in F]
        Y = [row - row.mean() for row in Y]

    period, n_periods = 0, 0
    found = []
    if periodic is not None:
        if periodic == "auto":
            # Candidate and check on the first trial; the other trials must repeat with the same
            # period over most of their length too (one pass each).
            first = detect_period(F[0])
            if first[0] > 0:
                found = [first]
                atol = PERIODIC_TOLERANCE * np.max(np.abs(F[0] - F[0].mean()))
                for row in F[1:]:
                    s, m = _periodic_run(row, first[0], atol)
                    if m < MIN_PERIODS or m * first[0] < MIN_PERIODIC_COVERAGE * row.size:
                        found = []
                        break
                    found.append((first[0], s, m))
                period = first[0] if found else 0
        else:
            period = int(periodic)
            if period < MIN_PERIOD_SAMPLES or period > F[0].size // 2:
                raise ParameterError(
                    f"period {period} samples must be between {MIN_PERIOD_SAMPLES} and half the "
                    f"record ({F[0].size // 2})"
                )
            found = [(period, 0, F[0].size // period) for _ in F]
    if period:
        # Blocks of whole steady-state periods as (m, P) views; the first period (settling
        # transient) is dropped.
        Fb, Yb = [], []
        for row_f, row_y, (P, s, m) in zip(F, Y, found):
            if m < 2:
                raise InputError(f"only {m} whole period(s) of {P} samples: at least 2 are needed")
            a0, cnt = (s + P, m - 1) if m >= 3 else (s, m)
            Fb.append(row_f[a0:a0 + cnt * P].reshape(cnt, P))
            Yb.append(row_y[a0:a0 + cnt * P].reshape(cnt, P))
        n_periods = sum(blk.shape[0] for blk in Fb) // len(F)
        leakage_used = "periodic"
    else:
        Fb, Yb = [row[None, :] for row in F], [row[None, :] for row in Y]
        leakage_used = leakage
    n_rec = sum(blk.shape[0] for blk in Fb)
    n = Fb[0].shape[1]
    if n_rec < min_records:
        raise InputError(f"{n_rec} record(s) to average, at least {min_records} needed")

    nb = (n - 1) // 2  # bins 1..nb: DC and (n even) Nyquist, a real bin, dropped
    f_all = np.fft.rfftfreq(n, 1.0 / fs_hz)[1 : nb + 1]
    # All transforms (inputs first, then outputs) on two threads: numpy's FFT releases the GIL
    # (30-minute trials: 0.6 s per transform). Trials that replay the same force (teleid record)
    # share one transform. Then the mean input power, the kept bins, and per record the leakage
    # handling on the kept range only.
    from concurrent.futures import ThreadPoolExecutor

    same = [next((j for j in range(i) if Fb[j].shape == Fb[i].shape and np.array_equal(Fb[j], Fb[i])), i)
            for i in range(len(Fb))]
    spectra = [None] * len(Yb)

    def transform_output(i):
        spectra[i] = np.fft.rfft(Yb[i], axis=1)[:, 1 : nb + 1]

    with ThreadPoolExecutor(max_workers=2) as pool:
        ufut = {j: pool.submit(lambda b: np.fft.rfft(b, axis=1)[:, 1 : nb + 1], Fb[j]) for j in sorted(set(same))}
        xfut = [pool.submit(transform_output, i) for i in range(len(Yb))]
        distinct = {j: fut.result() for j, fut in ufut.items()}
        Ub = [distinct[j] for j in same]
        # sum over records of |F|^2, each distinct block once times the records that share it
        power = sum(same.count(j) * np.sum(u.real**2 + u.imag**2, axis=0) for j, u in distinct.items()) / n_rec
        del distinct, ufut
        if power.size == 0 or power.max() == 0:
            raise InputError("the force has no energy at any frequency above DC")
        keep = power >= min_input_fraction * power.max()
        ik = np.flatnonzero(keep)
        lo = max(int(ik[0]) - 2 * LRM_HALF_WIDTH, 0)
        hi = min(int(ik[-1]) + 2 * LRM_HALF_WIDTH + 1, nb)

        sums = _power_sums(n, np.arange(lo + 1, hi + 1), 3) if leakage_used in ("line", "transient") else None

        def output_spectrum(i):
            xfut[i].result()  # submitted earlier, so already running or done: no wait on the queue
            X, spectra[i] = spectra[i], None
            if leakage_used not in ("line", "transient"):
                return X[:, lo:hi], None
            row = Yb[i][0]
            x = _line_removed_spectrum(row, nb, lo, hi, spectrum=X[0], sums=sums)
            del X
            if leakage_used == "line":
                return x[None, :], None
            xh = x + _hermite_minus_line_spectrum(row, fs_hz, lo, hi, sums=sums)
            x, w_sep = _transient_corrected(x, xh, Ub[i][0, lo:hi], lo + 1)
            return x[None, :], w_sep

        done = list(pool.map(output_spectrum, range(len(Yb))))
    Xw_rows = [x for x, _ in done]
    w_sum = sum(w for _, w in done) if leakage_used == "transient" else None
    del done
    if leakage_used == "transient":
        # Below the lowest bin where the local model separates G F from T in every record, the
        # input is itself smooth (a sweep's end acting as a pulse below its last frequency), the
        # transient, largest at low frequency, cannot be removed there, and those bins are dropped.
        full_w = np.flatnonzero(w_sum >= n_rec * (1 - 1e-12))
        keep[: lo + (int(full_w[0]) if full_w.size else 0)] = False
    Uk_rows = [u[:, keep] for u in Ub]
    Xk_rows = [x[:, keep[lo:hi]] for x in Xw_rows]
    del Ub, Xw_rows
    f_hz = f_all[keep]
    Uk, Xk, power = np.concatenate(Uk_rows), np.concatenate(Xk_rows), power[keep]
    if f_hz.size < 3:
        raise InputError(f"only {f_hz.size} frequency bins carry input energy; at least 3 are needed")

    h = _half_widths(f_hz, smooth, log_smooth)
    width = 2 * h + 1
    ratios = Xk / Uk
    raw = ratios.mean(axis=0)
    # Output noise is smooth across bins, the input power is not (multisine harmonics, sweep
    # ripple): estimate the noise power N(k) = var(k) |F(k)|^2 locally and divide by |F(k)|^2.
    hv = np.maximum(h, 2)
    if n_rec >= 2:
        var = np.sum(np.abs(ratios - raw) ** 2, axis=0) / (n_rec * (n_rec - 1))
    else:
        local = boxcar(raw.real, hv) + 1j * boxcar(raw.imag, hv)
        var = np.abs(raw - local) ** 2 * (2 * hv + 1) / (2 * hv)
    var = boxcar(var * power, hv) / power
    sxf = boxcar(np.sum(Xk * Uk.conj(), axis=0), h)
    sff = boxcar(np.sum(np.abs(Uk) ** 2, axis=0), h)
    sxx = boxcar(np.sum(np.abs(Xk) ** 2, axis=0), h)
    den = sxx * sff
    coherence = np.abs(sxf) ** 2 / np.where(den > 0, den, 1.0)
    coherence = np.where((n_rec * width >= 2) & (den > 0), np.clip(coherence, 0.0, 1.0), np.nan)

    uncertainty = np.sqrt(var)
    if estimator == "etfe":
        mag = boxcar(np.abs(raw), h)
        phase = boxcar(np.unwrap(np.angle(raw)), h)
    else:
        h1 = sxf / sff  # smoothed cross- over auto-spectrum
        raw = np.sum(Xk * Uk.conj(), axis=0) / np.sum(np.abs(Uk) ** 2, axis=0)  # per bin, unsmoothed
        mag = np.abs(h1)
        phase = np.unwrap(np.angle(h1))

    order = {"position": 0, "velocity": 1, "acceleration": 2}[output_kind]
    if order:
        jw = (2j * np.pi * f_hz) ** order
        raw = raw / jw
        mag = mag / np.abs(jw)
        phase = phase - order * np.pi / 2
        uncertainty = uncertainty / np.abs(jw)
    response = mag * np.exp(1j * phase)
    return FrequencyResponse(
        f_hz=f_hz,
        response=response,
        magnitude=mag,
        phase=phase,
        uncertainty=uncertainty,
        coherence=coherence,
        raw_response=raw,
        input_power=power,
        n_trials=n_rec,
        sample_rate_hz=float(fs_hz),
        estimator=estimator,
        smooth_bins=smooth,
        log_smooth=bool(log_smooth),
        leakage=leakage_used,
        n_periods=n_periods,
        period_samples=period,
        output_kind=output_kind,
        record_samples=n,
        intersample=intersample,
    )


def etfe_from_recording(recording, **options) -> FrequencyResponse:
    """:func:`etfe` on the trials of a :class:`sysid.logs.Recording` (all trials equally long).

    Errors about the data name the file(s) and, where one trial is at fault, the trial.
    """
    for t in recording.trials:
        if np.all(t.force == t.force[0]):
            where = f"{t.source}: trial {t.name}" if t.source else f"trial {t.name}"
            raise InputError(f"{where}: the force is constant (zero excitation): nothing to estimate")
    where = ", ".join(recording.sources) or ", ".join(dict.fromkeys(t.source for t in recording.trials if t.source))
    lengths = {len(t) for t in recording.trials}
    if len(lengths) != 1:
        each = ", ".join(f"{t.source + ': ' if t.source else ''}{t.name} {len(t)}" for t in recording.trials)
        raise InputError(
            f"trials have different lengths ({each} samples); the ETFE averages bins of equal "
            "records (cut the logs to one length)"
        )
    try:
        return etfe(
            [t.force for t in recording.trials],
            [t.output for t in recording.trials],
            recording.sample_rate_hz,
            output_kind=recording.output_kind,
            **{"intersample": recording.attrs.get("intersample", "zoh"), **options},
        )
    except InputError as exc:
        if where and not str(exc).startswith(where):
            raise InputError(f"{where}: {exc}") from None
        raise


FIT_MAX_BINS = 2000  # thin_response: log-spaced groups over the kept band


def thin_response(fr: FrequencyResponse, *, max_bins: int = FIT_MAX_BINS) -> FrequencyResponse:
    """``fr`` averaged over at most ``max_bins`` log-spaced groups of adjacent bins, for fitting.

    A 30-minute record at 5 kHz has 360,000 kept bins 1/1800 Hz apart: a least-squares fit on all
    of them costs 1,400 evaluations x 360,000 bins (95 s) for the information of far fewer, since
    the response changes over a fraction of a mode's bandwidth, not over 1/1800 Hz. The groups
    have edges ``geomspace(f_min, f_max, max_bins + 1)``, so where bins are sparser than that
    grid (every record up to ~2000 kept bins, e.g. the paper's 3 s protocol) each bin is its own
    group and ``fr`` is returned unchanged.

    Notes
    -----
    Per group g of n_g bins: f, raw_response, magnitude, phase, coherence and input power are the
    means over the group; the response is magnitude exp(j phase); the uncertainty is that of a
    mean of independent bins, sigma_g = sqrt(sum sigma_k^2) / n_g (output noise is independent
    from bin to bin). Averaging a response over a relative width r biases it by about
    (r / zeta)^2 / 24 of its value at a mode of damping ratio zeta (the curvature of a Lorentzian):
    with 2000 groups over 0.1-200 Hz, r = 0.38 %, i.e. 0.07 % at the default testbed's 72 Hz mode
    (zeta 0.03), far below the 1 % the fits must meet.
    """
    f = fr.f_hz
    if f.size <= max_bins:
        return fr
    edges = np.geomspace(f[0], f[-1], max_bins + 1)
    g = np.clip(np.searchsorted(edges, f, side="right") - 1, 0, max_bins - 1)
    starts = np.flatnonzero(np.concatenate([[True], g[1:] != g[:-1]]))
    if starts.size == f.size:
        return fr
    counts = np.diff(np.append(starts, f.size))

    def mean(v):
        return np.add.reduceat(v, starts) / counts

    from dataclasses import replace

    mag, phase = mean(fr.magnitude), mean(fr.phase)
    return replace(
        fr,
        f_hz=mean(f),
        response=mag * np.exp(1j * phase),
        magnitude=mag,
        phase=phase,
        uncertainty=np.sqrt(np.add.reduceat(fr.uncertainty**2, starts)) / counts,
        coherence=mean(fr.coherence),
        raw_response=mean(fr.raw_response),
        input_power=mean(fr.input_power),
    )


def _as_records(values, what: str) -> list[np.ndarray]:
    """The records as a list of 1-D float64 arrays: views of the caller's arrays where they already
    are float64 (rows of a 2-D array, or a sequence of 1-D arrays), never one stacked copy."""
    try:
        if isinstance(values, np.ndarray) or not isinstance(values, (list, tuple)):
            arr = np.atleast_2d(np.asarray(values, dtype=float))
            rows = list(arr) if arr.ndim == 2 else None
            shape = arr.shape
        else:
            rows = [np.asarray(v, dtype=float) for v in values]
            shape = (len(rows), *rows[0].shape) if rows else (0,)
            if not rows or any(r.ndim != 1 for r in rows):
                rows = None
            elif any(r.size != rows[0].size for r in rows):
                raise ValueError
    except (ValueError, TypeError):
        raise InputError(f"{what} records must be numeric arrays of equal length") from None
    if rows is None:
        raise InputError(f"{what}: expected (n_trials, n) samples, got shape {shape}")
    if rows[0].size < 2 * LRM_HALF_WIDTH + 8:
        raise InputError(f"{what}: {rows[0].size} samples per record is too few")
    return rows


def write_etfe(path, fr: FrequencyResponse, *, attrs: dict | None = None, force: bool = False) -> None:
    """Write ``fr`` as HDF5: f_hz, response (complex), magnitude, phase, uncertainty, coherence."""
    import h5py

    from .files import write_with

    def writer(tmp):
        with h5py.File(tmp, "w") as h5:
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v
            h5.attrs["schema"] = "teleid-etfe"
            h5.attrs["schema_version"] = 1
            h5.attrs["sample_rate_hz"] = fr.sample_rate_hz
            h5.attrs["estimator"] = fr.estimator
            h5.attrs["smooth_bins"] = fr.smooth_bins
            h5.attrs["log_smooth"] = fr.log_smooth
            h5.attrs["leakage"] = fr.leakage
            h5.attrs["n_trials"] = fr.n_trials
            for name, data, unit in (
                ("f_hz", fr.f_hz, "Hz"),
                ("response", fr.response, "m/N"),
                ("magnitude", fr.magnitude, "m/N"),
                ("phase", fr.phase, "rad"),
                ("uncertainty", fr.uncertainty, "m/N"),
                ("coherence", fr.coherence, "1"),
                ("raw_response", fr.raw_response, "m/N"),
            ):
                h5.create_dataset(name, data=data).attrs["unit"] = unit

    write_with(path, writer, force=force)
