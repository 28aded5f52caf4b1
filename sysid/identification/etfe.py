"""Empirical transfer function estimates (ETFE) from force -> motion logs (paper Sec. 5).

The paper's estimator: per trial the DFT of the position over the DFT of the force, the trials
averaged in the complex domain, magnitude and phase smoothed with a boxcar of ``smooth`` bins; the
record's leakage removed (:mod:`sysid.identification.leakage`), a repeating force averaged period
by period (:mod:`sysid.identification.periodic`). Only bins with input energy are kept (as MATLAB's
etfe does), from the lowest where every record's transient is separated or small (SMALL_TRANSIENT):
below it nothing removes the transient (a 1800 s sweep: errors of 8-10^4 % there).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sysid.checks import check_choice, check_output_kind, check_rate
from sysid.errors import InputError, ParameterError
from sysid.frequency_response import ESTIMATORS, INTERSAMPLE, LEAKAGE_METHODS, FrequencyResponse, RecordSpectra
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

__all__ = ["FIT_MAX_BINS", "HALF_SHARE", "SMALL_TRANSIENT", "boxcar", "etfe", "etfe_from_recording", "smoothed_like",
           "smoothed_model", "thin_response"]

SMALL_TRANSIENT = 1e-3  # a bin the local model cannot separate is kept when its end-slope term is below this
HALF_SHARE = 0.1  # a half's least share of the two halves' input power, at 90 % of the excited bins
FIT_MAX_BINS = 2000  # thin_response: log-spaced groups over the kept band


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


def smoothed_like(fr: FrequencyResponse, f_hz: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` at bins ``f_hz`` of ``fr`` smoothed as ``fr.response`` was (the same window bias)."""
    v = np.asarray(values, dtype=complex)
    f = np.asarray(f_hz, dtype=float)
    h = _half_widths(f, fr.smooth_bins, fr.log_smooth)
    if fr.estimator == "h1":  # sum X F* / sum |F|^2 over the window: weighted by the input's power
        power = fr.input_power[np.clip(np.searchsorted(fr.f_hz, f), 0, fr.f_hz.size - 1)]
        return (boxcar(v.real * power, h) + 1j * boxcar(v.imag * power, h)) / boxcar(power, h)
    return boxcar(np.abs(v), h) * np.exp(1j * boxcar(np.unwrap(np.angle(v)), h))


def smoothed_model(fr: FrequencyResponse, f_hz: np.ndarray, model) -> np.ndarray:
    """``model`` (f [Hz] -> response) smoothed as ``fr.response`` was, from ``fr``'s bins around ``f_hz``."""
    f = np.asarray(f_hz, dtype=float)
    idx = np.clip(np.searchsorted(fr.f_hz, f), 0, fr.f_hz.size - 1)
    h = _half_widths(fr.f_hz, fr.smooth_bins, fr.log_smooth)
    lo = max(int(idx[0] - h[idx[0]]), 0)
    hi = min(int(idx[-1] + h[idx[-1]]) + 1, fr.f_hz.size)
    around = fr.f_hz[lo:hi]
    return smoothed_like(fr, around, model(around))[idx - lo]


def _half_widths(f_hz: np.ndarray, smooth: int, log_smooth: bool) -> np.ndarray:
    if not log_smooth:
        return np.full(f_hz.size, (smooth - 1) // 2)
    # Constant relative bandwidth: the window spans f (1 +- smooth/200), i.e. smooth % of f.
    df = np.median(np.diff(f_hz)) if f_hz.size > 1 else 1.0
    return np.maximum(0, np.round(f_hz * smooth / 200.0 / df)).astype(int)


@dataclass(frozen=True)
class _Plan:
    """The options of :func:`etfe` (its defaults), checked."""

    fs_hz: float
    output_kind: str = "position"
    estimator: str = "etfe"
    smooth: int = 5
    log_smooth: bool = False
    leakage: str = "transient"
    periodic: str | int | None = "auto"
    detrend: bool = False
    min_input_fraction: float = 1e-4
    min_records: int = 1
    intersample: str = "zoh"

    def __post_init__(self):
        check_choice(self.estimator, (*ESTIMATORS, "auto"), "estimator")
        check_choice(self.leakage, LEAKAGE_METHODS, "leakage")
        check_output_kind(self.output_kind)
        check_choice(self.intersample, INTERSAMPLE, "intersample")
        object.__setattr__(self, "fs_hz", check_rate(self.fs_hz))
        if int(self.smooth) != self.smooth or self.smooth < 1:
            raise ParameterError(f"smooth = {self.smooth!r} bins must be a whole number >= 1")
        object.__setattr__(self, "smooth", int(self.smooth))


@dataclass(frozen=True)
class _Blocks:
    """The records to average: per trial an (m, P) view of its samples (m periods, or one record)."""

    forces: list[np.ndarray]
    outputs: list[np.ndarray]
    period: int  # samples per period, 0 when not periodic
    n_periods: int  # periods per trial averaged
    leakage: str  # "periodic", or the plan's method for a non-periodic record
    halves: bool = False  # one trial, split into its two halves

    @property
    def n_records(self) -> int:
        return sum(blk.shape[0] for blk in self.forces)

    @property
    def record_samples(self) -> int:
        return self.forces[0].shape[1]


@dataclass(frozen=True)
class _Spectra:
    """The kept bins: frequencies, input and output DFTs of every record, mean input power."""

    f_hz: np.ndarray
    U: np.ndarray  # (records, bins)
    X: np.ndarray
    power: np.ndarray
    start_reason: str = ""


@dataclass(frozen=True)
class _Window:
    """The bins lo+1 .. hi the leakage removal works on, with their power sums."""

    lo: int
    hi: int
    n_bins: int  # bins 1 .. n_bins of the DFT
    sums: list | None


def etfe(force_n, output, fs_hz: float, **options) -> FrequencyResponse:
    """Estimate the force -> position frequency response from one or more records.

    Parameters
    ----------
    force_n, output : array (n,) or (n_trials, n), or sequences of equal-length 1-D arrays
        Force [N], held over [kT, (k+1)T), and the ``output_kind`` output at kT (position [m], velocity
        [m/s] or acceleration [m/s^2], divided by (j w)^1 or (j w)^2).

    Other Parameters
    ----------------
    estimator : {"etfe", "h1", "auto"}
        "etfe" (paper): the mean of X/F over records, then the boxcar of magnitude and phase; "h1":
        sum X F* / sum |F|^2 over records and the window; "auto": "etfe" when every record plays the
        same force, else "h1" (the mean of ratios is dominated by the records whose |F| is small).
    smooth, log_smooth, leakage, periodic, detrend, min_input_fraction, min_records, intersample
        The boxcar's bins (with ``log_smooth`` spanning f (1 +- smooth/200)); "transient", "line" or
        "none"; "auto", a period in samples or None; remove each record's mean; the kept bins' least
        input power (of the largest); the fewest records; the force held ("zoh") or band-limited ("bl").

    Notes
    -----
    The error of ``raw_response``: with M >= 2 records the standard error of the complex mean,
    s^2(k) = sum_r |G_r(k) - G(k)|^2 / (M (M - 1)); with one record the spread of the raw ratio
    about its local mean. Output noise is smooth in frequency and the input power P(k) is not, so
    sigma^2(k) = <s^2 P>(k) / P(k), <.> a boxcar of at least 5 bins. For "h1" with M >= 2 records
    the least-squares error of the ratio, sigma^2(k) = <sum_r |X_r - H1 F_r|^2>(k) / ((M - 1) sum_r
    |F_r(k)|^2). Coherence: |sum X F*|^2 / (sum |X|^2 sum |F|^2), over records and window bins.

    Examples
    --------
    The paper's protocol on the bundled testbed, noise-free: the structural mode at 72 Hz.

    >>> import numpy as np
    >>> from sysid.identification.etfe import etfe
    >>> from sysid.identification.excitation import SweepDesign, swept_sine
    >>> from sysid.simulated_rig import simulate_master
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> exc = swept_sine(SweepDesign())
    >>> x = simulate_master(DEFAULT_TESTBED.ideal(), exc.force_n, exc.sample_rate_hz)
    >>> fr = etfe(exc.force_n, x, exc.sample_rate_hz)
    >>> fr.n_trials, fr.leakage, fr.df_hz
    (1, 'transient', 0.3333333333333333)
    >>> H = np.abs(fr.response) * (2 * np.pi * fr.f_hz) ** 2  # |G| w^2 peaks at the structural mode
    >>> near = (fr.f_hz > 30) & (fr.f_hz < 150)
    >>> round(float(fr.f_hz[near][np.argmax(H[near])]))
    72
    """
    plan = _Plan(fs_hz, **options)
    forces, outputs = _records(force_n, output, detrend=plan.detrend)
    blocks = _blocks(forces, outputs, plan)
    if plan.estimator == "auto":
        plan = replace(plan, estimator="etfe" if _same_force(blocks) else "h1")
    return _estimate(_kept_spectra(blocks, plan), blocks, plan)


def _same_force(blocks: _Blocks) -> bool:
    """Every record plays the same force (the mean of X_r/F_r and H1 are then one estimate)."""
    first = blocks.forces[0][0]
    return all(np.array_equal(row, first) for blk in blocks.forces for row in blk)


def _records(force_n, output, *, detrend: bool) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The records as 1-D views of the caller's arrays, checked finite and excited, detrended if asked."""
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
    return F, Y


def _blocks(F: list[np.ndarray], Y: list[np.ndarray], plan: _Plan) -> _Blocks:
    """Every whole period after the first as a record when the force repeats, else each trial."""
    found = _periods(F, plan.periodic)
    if found:
        # (m, P) views; the first period (settling transient) is dropped.
        Fb, Yb = [], []
        for row_f, row_y, (P, s, m) in zip(F, Y, found, strict=True):
            if m < 2:
                raise InputError(f"only {m} whole period(s) of {P} samples: at least 2 are needed")
            a0, cnt = (s + P, m - 1) if m >= 3 else (s, m)
            Fb.append(row_f[a0:a0 + cnt * P].reshape(cnt, P))
            Yb.append(row_y[a0:a0 + cnt * P].reshape(cnt, P))
        blocks = _Blocks(Fb, Yb, period=found[0][0], n_periods=sum(blk.shape[0] for blk in Fb) // len(F),
                         leakage="periodic")
    elif len(F) == 1 and _stationary(F[0]):  # one record: its halves, so that one can be held out
        n = F[0].size // 2
        halves = [slice(0, n), slice(n, 2 * n)]
        blocks = _Blocks([F[0][h][None, :] for h in halves], [Y[0][h][None, :] for h in halves], period=0,
                         n_periods=0, leakage=plan.leakage, halves=True)
    else:
        blocks = _Blocks([row[None, :] for row in F], [row[None, :] for row in Y], period=0, n_periods=0,
                         leakage=plan.leakage)
    if blocks.n_records < plan.min_records:
        raise InputError(f"{blocks.n_records} record(s) to average, at least {plan.min_records} needed")
    return blocks


def _stationary(force: np.ndarray) -> bool:
    """Whether the halves of one record excite the same bins (a random drive's do, a sweep's do not)."""
    n = force.size // 2
    if n < 64:
        return False
    a, b = (boxcar(np.abs(np.fft.rfft(h)) ** 2, np.full(n // 2 + 1, 4)) for h in (force[:n], force[n:2 * n]))
    total = a + b
    energetic = total > 1e-3 * total.max()
    share = np.minimum(a, b)[energetic] / total[energetic]
    return bool(np.mean(share >= HALF_SHARE) >= 0.9)


def _periods(F: list[np.ndarray], periodic: str | int | None) -> list[tuple[int, int, int]]:
    """(period, start, whole periods) per trial, or [] for a non-periodic excitation."""
    if periodic is None:
        return []
    if periodic == "auto":
        first = detect_period(F[0])
        if first[0] <= 0:
            return []
        found = [first]
        atol = PERIODIC_TOLERANCE * np.max(np.abs(F[0] - F[0].mean()))
        for row in F[1:]:
            s, m = periodic_run(row, first[0], atol)
            if m < MIN_PERIODS or m * first[0] < MIN_PERIODIC_COVERAGE * row.size:
                return []
            found.append((first[0], s, m))
        return found
    period = int(periodic)
    if period < MIN_PERIOD_SAMPLES or period > F[0].size // 2:
        raise ParameterError(f"period {period} samples must be between {MIN_PERIOD_SAMPLES} and half the "
                             f"record ({F[0].size // 2})")
    return [(period, 0, F[0].size // period) for _ in F]


def _kept_spectra(blocks: _Blocks, plan: _Plan) -> _Spectra:
    """DFTs of every record (bins 1 .. (n - 1) // 2, two threads), the bins with input energy, the leakage removed."""
    from concurrent.futures import ThreadPoolExecutor

    Fb, Yb, n_rec, n = blocks.forces, blocks.outputs, blocks.n_records, blocks.record_samples
    nb = (n - 1) // 2
    same = [next((j for j in range(i) if Fb[j].shape == Fb[i].shape and np.array_equal(Fb[j], Fb[i])), i)
            for i in range(len(Fb))]
    spectra: list[np.ndarray | None] = [None] * len(Yb)

    def transform_output(i):
        spectra[i] = _dft_bins(Yb[i], nb)

    with ThreadPoolExecutor(max_workers=2) as pool:
        ufut = {j: pool.submit(_dft_bins, Fb[j], nb) for j in sorted(set(same))}
        xfut = [pool.submit(transform_output, i) for i in range(len(Yb))]
        distinct = {j: fut.result() for j, fut in ufut.items()}
        Ub = [distinct[j] for j in same]
        # sum over records of |F|^2, each distinct block once times the records that share it
        power = np.sum([same.count(j) * np.sum(u.real**2 + u.imag**2, axis=0) for j, u in distinct.items()],
                       axis=0) / n_rec
        del distinct, ufut
        if power.size == 0 or power.max() == 0:
            raise InputError("the force has no energy at any frequency above DC")
        keep = power >= plan.min_input_fraction * power.max()
        energetic = keep.copy()
        window = _leakage_window(keep, n, blocks.leakage)

        def output_spectrum(i):
            xfut[i].result()  # submitted earlier, so already running or done: no wait on the queue
            X, spectra[i] = spectra[i], None
            return _leakage_removed(X, Yb[i][0], Ub[i][0], window, blocks.leakage, plan.fs_hz)

        done = list(pool.map(output_spectrum, range(len(Yb))))
    Xw_rows = [x for x, _ in done]
    if blocks.leakage == "transient":
        # below the lowest bin where every record's transient is separated or small, nothing removes it
        trusted = np.flatnonzero(np.all([t for _, t in done], axis=0))
        keep[: window.lo + (int(trusted[0]) if trusted.size else 0)] = False
    del done
    f_hz = np.fft.rfftfreq(n, 1.0 / plan.fs_hz)[1 : nb + 1][keep]
    if f_hz.size < 3:
        raise InputError(f"only {f_hz.size} frequency bins carry input energy; at least 3 are needed")
    return _Spectra(f_hz=f_hz, U=_taken(Ub, keep), X=_taken(Xw_rows, keep[window.lo:window.hi]),
                    power=power[keep], start_reason=_start_reason(energetic, keep, f_hz[0], plan))


def _start_reason(energetic: np.ndarray, keep: np.ndarray, f0_hz: float, plan: _Plan) -> str:
    """Why the kept bins start where they do, in words for the summary."""
    first = int(np.flatnonzero(keep)[0])
    if first > int(np.flatnonzero(energetic)[0]):
        return (f"below {f0_hz:.3g} Hz the record's transient cannot be told from the response (the force is "
                "smooth in frequency there, as a sweep's end or a record ending mid-motion); whole periods of a "
                "periodic excitation, or a tail of zero force (teleid excite --tail), keep those bins")
    if first > 0:
        return f"below {f0_hz:.3g} Hz the force carries less than {plan.min_input_fraction:g} of its peak power"
    return "at the lowest bin above DC (one cycle per record)"


def _taken(rows: list[np.ndarray], mask: np.ndarray) -> np.ndarray:
    """The masked columns of every block, stacked, each released from ``rows`` as it is taken."""
    parts = []
    while rows:
        parts.append(rows.pop(0)[:, mask])
    return np.concatenate(parts)


def _dft_bins(block: np.ndarray, nb: int) -> np.ndarray:
    return np.fft.rfft(block, axis=1)[:, 1 : nb + 1]


def _leakage_window(keep: np.ndarray, n: int, leakage: str) -> _Window:
    ik = np.flatnonzero(keep)
    nb = keep.size
    lo = max(int(ik[0]) - 2 * LRM_HALF_WIDTH, 0)
    hi = min(int(ik[-1]) + 2 * LRM_HALF_WIDTH + 1, nb)
    sums = power_sums(n, np.arange(lo + 1, hi + 1), 3) if leakage in ("line", "transient") else None
    return _Window(lo=lo, hi=hi, n_bins=nb, sums=sums)


def _leakage_removed(X: np.ndarray, y: np.ndarray, u: np.ndarray, window: _Window, leakage: str,
                     fs_hz: float) -> tuple[np.ndarray, np.ndarray | None]:
    """One record's output DFT on the window, its leakage handled; for "transient" which bins are trusted."""
    lo, hi = window.lo, window.hi
    if leakage not in ("line", "transient"):
        return X[:, lo:hi], None
    x = line_removed_spectrum(y, window.n_bins, lo, hi, spectrum=X[0], sums=window.sums)
    if leakage == "line":
        return x[None, :], None
    slope_term = hermite_minus_line_spectrum(y, fs_hz, lo, hi, sums=window.sums)
    x, w_sep = transient_corrected(x, x + slope_term, u[lo:hi], lo + 1)
    return x[None, :], (w_sep >= 1.0) | (np.abs(slope_term) <= SMALL_TRANSIENT * np.abs(x))


def _estimate(spectra: _Spectra, blocks: _Blocks, plan: _Plan) -> FrequencyResponse:
    """The average over records, smoothed, with its error and coherence (:func:`etfe`), in position."""
    f_hz, Uk, Xk, power, n_rec = spectra.f_hz, spectra.U, spectra.X, spectra.power, blocks.n_records
    h = _half_widths(f_hz, plan.smooth, plan.log_smooth)
    ratios = Xk / Uk
    raw = ratios.mean(axis=0)
    uncertainty = np.sqrt(_variance(ratios, raw, power, h, n_rec))
    del ratios
    sxf = boxcar(np.sum(Xk * Uk.conj(), axis=0), h)
    sff = boxcar(np.sum(np.abs(Uk) ** 2, axis=0), h)
    sxx = boxcar(np.sum(np.abs(Xk) ** 2, axis=0), h)
    den = sxx * sff
    coherence = np.abs(sxf) ** 2 / np.where(den > 0, den, 1.0)
    coherence = np.where((n_rec * (2 * h + 1) >= 2) & (den > 0), np.clip(coherence, 0.0, 1.0), np.nan)
    if plan.estimator == "etfe":
        mag = boxcar(np.abs(raw), h)
        phase = boxcar(np.unwrap(np.angle(raw)), h)
    else:
        h1 = sxf / sff  # smoothed cross- over auto-spectrum
        suu = np.sum(np.abs(Uk) ** 2, axis=0)
        raw = np.sum(Xk * Uk.conj(), axis=0) / suu  # per bin, unsmoothed
        if n_rec >= 2:  # the least-squares error of H1 itself (the ratios' spread overstates it)
            residual = np.sum(np.abs(Xk - raw * Uk) ** 2, axis=0)
            uncertainty = np.sqrt(boxcar(residual, np.maximum(h, 2)) / ((n_rec - 1) * suu))
        mag = np.abs(h1)
        phase = np.unwrap(np.angle(h1))
    order = {"position": 0, "velocity": 1, "acceleration": 2}[plan.output_kind]
    sxu, sxx = Xk * Uk.conj(), np.abs(Xk) ** 2
    if order:
        jw = (2j * np.pi * f_hz) ** order
        raw = raw / jw
        mag = mag / np.abs(jw)
        phase = phase - order * np.pi / 2
        uncertainty = uncertainty / np.abs(jw)
        sxu, sxx = sxu / jw, sxx / np.abs(jw) ** 2
    records = RecordSpectra(sxu=sxu, suu=np.abs(Uk) ** 2, sxx=sxx, counts=np.ones(f_hz.size, dtype=int))
    return FrequencyResponse(
        f_hz=f_hz, response=mag * np.exp(1j * phase), magnitude=mag, phase=phase, uncertainty=uncertainty,
        coherence=coherence, raw_response=raw, input_power=power, n_trials=n_rec, sample_rate_hz=plan.fs_hz,
        estimator=plan.estimator, smooth_bins=plan.smooth, log_smooth=bool(plan.log_smooth), leakage=blocks.leakage,
        n_periods=blocks.n_periods, period_samples=blocks.period, output_kind=plan.output_kind,
        record_samples=blocks.record_samples, intersample=plan.intersample, records=records,
        start_reason=spectra.start_reason, halves=blocks.halves)


def _variance(ratios: np.ndarray, raw: np.ndarray, power: np.ndarray, h: np.ndarray, n_rec: int) -> np.ndarray:
    """sigma^2 of ``raw`` per bin (:func:`etfe`'s Notes)."""
    hv = np.maximum(h, 2)
    if n_rec >= 2:
        var = np.sum(np.abs(ratios - raw) ** 2, axis=0) / (n_rec * (n_rec - 1))
    else:
        local = boxcar(raw.real, hv) + 1j * boxcar(raw.imag, hv)
        var = np.abs(raw - local) ** 2 * (2 * hv + 1) / (2 * hv)
    return boxcar(var * power, hv) / power


def etfe_from_recording(recording, **options) -> FrequencyResponse:
    """:func:`etfe` on the trials of a :class:`sysid.io.recording.Recording`, errors naming the files."""
    for t in recording.trials:
        if np.all(t.force == t.force[0]):
            where = f"{t.source}: trial {t.name}" if t.source else f"trial {t.name}"
            raise InputError(f"{where}: the force is constant (zero excitation): nothing to estimate")
    where = ", ".join(recording.sources) or ", ".join(dict.fromkeys(t.source for t in recording.trials if t.source))
    lengths = {len(t) for t in recording.trials}
    if len(lengths) != 1:
        each = ", ".join(f"{t.source + ': ' if t.source else ''}{t.name} {len(t)}" for t in recording.trials)
        raise InputError(f"trials have different lengths ({each} samples); the ETFE averages bins of equal "
                         "records (cut the logs to one length)")
    try:
        return etfe([t.force for t in recording.trials], [t.output for t in recording.trials],
                    recording.sample_rate_hz, output_kind=recording.output_kind,
                    **{"intersample": recording.attrs.get("intersample", "zoh"), **options})
    except InputError as exc:
        if where and not str(exc).startswith(where):
            raise InputError(f"{where}: {exc}") from None
        raise


def thin_response(fr: FrequencyResponse, *, max_bins: int = FIT_MAX_BINS) -> FrequencyResponse:
    """``fr`` averaged over at most ``max_bins`` log-spaced groups of adjacent bins, for fitting (a
    30-minute record has 360,000 bins; up to ~2000, ``fr`` is returned unchanged).

    Notes
    -----
    Per group: means of f, raw_response, magnitude, phase, coherence and input power, sigma_g =
    sqrt(sum sigma_k^2) / n_g, the records' spectra summed. A group of relative width r biases a mode
    of damping zeta by (r / zeta)^2 / 24, as much as a held-out trial's noise behind a filter that
    attenuates it a thousandfold, so the fits average their model over each group (``f_spread_hz``).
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

    mag, phase = mean(fr.magnitude), mean(fr.phase)
    records = fr.records
    if records is not None:
        def total(v):
            return np.add.reduceat(v, starts, axis=-1)

        records = RecordSpectra(total(records.sxu), total(records.suu), total(records.sxx), total(records.counts))
    f_mean = mean(f)
    spread = np.sqrt(np.maximum(mean(f * f) - f_mean**2, 0.0))
    return replace(fr, f_hz=f_mean, f_spread_hz=spread, response=mag * np.exp(1j * phase), magnitude=mag,
                   phase=phase, uncertainty=np.sqrt(np.add.reduceat(fr.uncertainty**2, starts)) / counts,
                   coherence=mean(fr.coherence), raw_response=mean(fr.raw_response),
                   input_power=mean(fr.input_power), records=records)


def _as_records(values, what: str) -> list[np.ndarray]:
    """The records as 1-D float64 arrays, views of the caller's where they already are float64."""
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
