"""Empirical transfer function estimates (ETFE) from force -> motion logs (paper Sec. 5).

The default is the paper's estimator: per trial, the DFT of the position divided by the DFT of the
force; the trials averaged in the complex domain; magnitude and phase smoothed with a boxcar of
``smooth`` bins. Two things are added because the paper's protocol needs them:

Leakage of the non-periodic record (``leakage="transient"``, the default)
    The record does not end in a steady state, so its DFT holds a transient term besides G F. The
    end-point line is removed, the remaining transient estimated bin by bin by a local rational
    model, or where that cannot separate it from G F, the end-slope cubic removed instead; then
    the paper's ratio is formed (the derivation and the methods: :mod:`sysid.identification.leakage`).
    ``leakage="line"`` removes the line only, ``"none"`` gives the paper's bare ratio.

Periodic excitation (``periodic="auto"``)
    When the force repeats, every whole steady-state period after the first is one record, with
    no leakage to remove (detection and its limits: :mod:`sysid.identification.periodic`).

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

import numpy as np

from sysid.checks import check_choice, check_output_kind, check_rate
from sysid.errors import InputError, ParameterError
from sysid.frequency_response import ESTIMATORS, INTERSAMPLE, LEAKAGE_METHODS, FrequencyResponse
from sysid.identification.leakage import (
    LRM_HALF_WIDTH,
    hermite_minus_line_spectrum,
    line_removed_spectrum,
    power_sums,
    transient_corrected,
)
from sysid.identification.periodic import (
    MIN_PERIOD_SAMPLES,
    MIN_PERIODIC_COVERAGE,
    MIN_PERIODS,
    PERIODIC_TOLERANCE,
    detect_period,
    periodic_run,
)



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
        Handling of the non-periodic record (module docstring; :mod:`sysid.identification.leakage`).
    periodic : "auto", int or None
        "auto" detects whole periods of the force (:func:`sysid.identification.periodic.detect_period`); an int
        gives the period in samples; None treats each trial as one non-periodic record.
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
    check_choice(estimator, ESTIMATORS, "estimator")
    check_choice(leakage, LEAKAGE_METHODS, "leakage")
    check_output_kind(output_kind)
    check_choice(intersample, INTERSAMPLE, "intersample")
    fs_hz = check_rate(fs_hz)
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
                    s, m = periodic_run(row, first[0], atol)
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

        sums = power_sums(n, np.arange(lo + 1, hi + 1), 3) if leakage_used in ("line", "transient") else None

        def output_spectrum(i):
            xfut[i].result()  # submitted earlier, so already running or done: no wait on the queue
            X, spectra[i] = spectra[i], None
            if leakage_used not in ("line", "transient"):
                return X[:, lo:hi], None
            row = Yb[i][0]
            x = line_removed_spectrum(row, nb, lo, hi, spectrum=X[0], sums=sums)
            del X
            if leakage_used == "line":
                return x[None, :], None
            xh = x + hermite_minus_line_spectrum(row, fs_hz, lo, hi, sums=sums)
            x, w_sep = transient_corrected(x, xh, Ub[i][0, lo:hi], lo + 1)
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
    """:func:`etfe` on the trials of a :class:`sysid.io.recording.Recording` (all trials equally long).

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

