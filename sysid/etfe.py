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
       :func:`local_rational_transient`; near the start of a sweep it cannot);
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
    period is treated as one record (steady state: no leakage, no transient removal).

Bins are kept where the input has energy: mean |F(k)|^2 at least ``min_input_fraction`` of its
maximum (MATLAB's etfe likewise reports only where the input spectrum is not negligible).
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
                             chunk: int = 20000, with_weight: bool = False):
    """Estimate the transient T(k) in X(k) = G F(k) + T(k) by the local rational method.

    On the bins k + r, |r| <= R (windows shifted inwards at the ends), solve in least squares
    X D(r) = N(r) U + M(r) with N, D polynomials of ``degree`` and M of ``transient_degree`` in r/R
    and D(0) = 1. T(k) = M(0), weighted by how well the window separates G U from T: the two are
    told apart only where U is not itself close to a low-order polynomial over the window (a sweep
    turns too slowly near its start), so with rho = the relative residual of U after a degree-2
    polynomial fit over the window, the estimate is applied in full for rho >= 0.6, not at all for
    rho <= 0.4 and linearly in between (``SEPARABLE_RHO``; a stricter (0.6, 0.8) halves the noise
    blow-ups near 100 Hz on noisy sweeps but leaves 2.5 % errors on noise-free cancelled records) (``with_weight=True`` also returns that weight; the caller
    falls back to the end-slope cubic where it is below 1).
    """
    nb = X.size
    R = half_width
    w = 2 * R + 1
    if nb < w:
        zero = np.zeros(nb, dtype=complex)
        return (zero, np.zeros(nb)) if with_weight else zero
    k = np.arange(nb)
    start = np.clip(k - R, 0, nb - w)
    offs = np.arange(w)
    # Residual projector of a degree-2 polynomial fit for each position of k in its window.
    proj = []
    for j in range(w):
        Pj = ((offs - j) / R)[:, None] ** np.arange(degree + 1)[None, :]
        proj.append(np.eye(w) - Pj @ np.linalg.pinv(Pj))
    proj = np.array(proj)
    out = np.empty(nb, dtype=complex)
    weight = np.empty(nb)
    for c0 in range(0, nb, chunk):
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


def detect_period(force: np.ndarray, *, tolerance: float = PERIODIC_TOLERANCE,
                  min_periods: int = MIN_PERIODS) -> tuple[int, int, int]:
    """Find whole periods of a repeating excitation in one record.

    Returns ``(period, start, n_periods)`` of the longest run of at least ``min_periods`` whole
    periods over which |F[k+P] - F[k]| stays below ``tolerance`` times the force's peak, or
    ``(0, 0, 0)`` when the force does not repeat. Candidate periods are the strongest peaks of the
    force's autocorrelation (lags from 32 samples to a third of the record).
    """
    f = np.asarray(force, dtype=float)
    f = f - f.mean()
    n = f.size
    peak = np.max(np.abs(f))
    if peak == 0 or n < min_periods * MIN_PERIOD_SAMPLES:
        return 0, 0, 0
    spec = np.fft.rfft(f, 2 * n)
    ac = np.fft.irfft(np.abs(spec) ** 2)[: n // min_periods + 1]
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
        ok = np.abs(f[P:] - f[:-P]) <= tolerance * peak  # sample k agrees with k + P
        # longest run of agreeing samples
        padded = np.concatenate([[False], ok, [False]])
        edges = np.flatnonzero(np.diff(padded.astype(int)))
        if edges.size == 0:
            continue
        runs = edges[1::2] - edges[::2]
        j = int(np.argmax(runs))
        run, s = int(runs[j]), int(edges[2 * j])
        periods = run // P + 1  # a run of length L covers L + P samples
        if periods >= min_periods and periods * P > best[2] * best[0]:
            best = (P, s, periods)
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
    F = _as_records(force_n, "force")
    Y = _as_records(output, "output")
    if F.shape != Y.shape:
        raise InputError(f"force records have shape {F.shape} but output records {Y.shape}")
    if not np.all(np.isfinite(F)) or not np.all(np.isfinite(Y)):
        raise InputError("force and output must be finite (NaN or infinite samples found)")
    if np.all(F == F[:, :1]):
        raise InputError("the force is constant (zero excitation): nothing to estimate")
    if detrend:
        F = F - F.mean(axis=1, keepdims=True)
        Y = Y - Y.mean(axis=1, keepdims=True)

    period, n_periods = 0, 0
    if periodic is not None:
        if periodic == "auto":
            found = [detect_period(row) for row in F]
            Ps = {p[0] for p in found}
            if len(Ps) == 1 and found[0][0] > 0:
                period = found[0][0]
        else:
            period = int(periodic)
            if period < MIN_PERIOD_SAMPLES or period > F.shape[1] // 2:
                raise ParameterError(
                    f"period {period} samples must be between {MIN_PERIOD_SAMPLES} and half the "
                    f"record ({F.shape[1] // 2})"
                )
            found = [(period, 0, F.shape[1] // period) for _ in F]
    if period:
        Fs, Ys = [], []
        for row_f, row_y, (P, s, m) in zip(F, Y, found):
            if m < 2:
                raise InputError(f"only {m} whole period(s) of {P} samples: at least 2 are needed")
            # Drop the first period (settling transient), keep whole steady-state periods.
            segs = range(s + P, s + m * P, P) if m >= 3 else range(s, s + m * P, P)
            Fs.extend(row_f[a:a + P] for a in segs)
            Ys.extend(row_y[a:a + P] for a in segs)
        n_periods = len(Fs) // F.shape[0]
        F, Y = np.array(Fs), np.array(Ys)
        leakage_used = "periodic"
    else:
        leakage_used = leakage
    n_rec, n = F.shape
    if n_rec < min_records:
        raise InputError(f"{n_rec} record(s) to average, at least {min_records} needed")

    if leakage_used == "transient":
        Yh = remove_hermite(Y, fs_hz)
    if leakage_used in ("line", "transient"):
        Y = remove_line(Y)
    Uf = np.fft.rfft(F, axis=1)[:, 1:]
    Xf = np.fft.rfft(Y, axis=1)[:, 1:]
    f_all = np.fft.rfftfreq(n, 1.0 / fs_hz)[1:]
    if n % 2 == 0:  # drop Nyquist: a real bin, half the information
        Uf, Xf, f_all = Uf[:, :-1], Xf[:, :-1], f_all[:-1]
    power = np.mean(np.abs(Uf) ** 2, axis=0)
    if power.size == 0 or power.max() == 0:
        raise InputError("the force has no energy at any frequency above DC")
    keep = power >= min_input_fraction * power.max()
    if leakage_used == "transient":
        # Only the bins kept (and the windows around them) need the transient estimate.
        ik = np.flatnonzero(keep)
        a = max(int(ik[0]) - 2 * LRM_HALF_WIDTH, 0)
        b = min(int(ik[-1]) + 2 * LRM_HALF_WIDTH + 1, Xf.shape[1])
        Xh = np.fft.rfft(Yh, axis=1)[:, 1 : Xf.shape[1] + 1]
        Xf = Xf.copy()
        for i in range(n_rec):
            T, w_sep = local_rational_transient(Xf[i, a:b], Uf[i, a:b], with_weight=True)
            Th = local_rational_transient(Xh[i, a:b], Uf[i, a:b])
            # Separable bins: line + local rational transient; elsewhere (the top of a sweep) the
            # end-slope cubic removes the next term of the leakage the local model cannot see.
            Xf[i, a:b] = w_sep * (Xf[i, a:b] - T) + (1.0 - w_sep) * (Xh[i, a:b] - Th)
    f_hz = f_all[keep]
    Uk, Xk, power = Uf[:, keep], Xf[:, keep], power[keep]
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


def _as_records(values, what: str) -> np.ndarray:
    try:
        arr = np.atleast_2d(np.asarray(values, dtype=float))
    except (ValueError, TypeError):
        raise InputError(f"{what} records must be numeric arrays of equal length") from None
    if arr.ndim != 2:
        raise InputError(f"{what}: expected (n_trials, n) samples, got shape {arr.shape}")
    if arr.shape[1] < 2 * LRM_HALF_WIDTH + 8:
        raise InputError(f"{what}: {arr.shape[1]} samples per record is too few")
    return arr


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
