"""Detection of a periodic excitation: whole periods of the force in one record (paper Sec. 5).

Every whole period after the first of a repeating force is one steady-state record, a view
``trial[s:s + m P].reshape(m, P)``; a period holds where |F[k+P] - F[k]| <= PERIODIC_TOLERANCE
max|F - mean(F)| at every sample (:func:`periodic_run`), the candidates from the autocorrelation.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DETECT_PREFIX_SAMPLES", "MIN_PARTIAL_COVERAGE", "MIN_PARTIAL_HARMONICS", "MIN_PERIODIC_COVERAGE",
           "MIN_PERIODS", "MIN_PERIOD_SAMPLES", "PERIODIC_TOLERANCE", "detect_period", "periodic_run"]

MIN_PERIODS = 3  # auto-detected periodic segments: one dropped as transient, >= 2 averaged
MIN_PERIOD_SAMPLES = 32
PERIODIC_TOLERANCE = 0.02  # |F[k+P] - F[k]| relative to the force's peak, over the segment
# Whole periods must cover this much of the record: room for a lead-in, while a slow sweep's local
# coincidences (it agrees with itself a cycle later where it changes slowly) cover 0.1-0.7 %.
MIN_PERIODIC_COVERAGE = 0.8
# A shorter segment is accepted when broadband, like a multisine section of a longer test record
# (a real one: 10 periods, 8.6 % of the file); a slow sweep's "period" holds a single sinusoid.
MIN_PARTIAL_COVERAGE = 0.05
MIN_PARTIAL_HARMONICS = 8  # harmonics of the period within 20 dB of its strongest one
DETECT_PREFIX_SAMPLES = 2**20  # candidate periods come from the autocorrelation of this prefix


def periodic_run(f: np.ndarray, period: int, atol: float) -> tuple[int, int]:
    """``(start, n_periods)`` of the longest run of whole periods agreeing to ``atol`` (0 periods: none)."""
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
    """``(period, start, n_periods)`` of the longest run of at least ``min_periods`` whole periods over
    which |F[k+P] - F[k]| stays below ``tolerance`` times the force's peak, covering ``min_coverage``
    of the record (or MIN_PARTIAL_COVERAGE when broadband); else ``(0, 0, 0)``. The candidates are
    the autocorrelation peaks of the first ``prefix`` samples (lags 32 .. a third of it, 70 s at 5 kHz);
    the best whose run reaches the prefix's end is checked over the whole record in one pass."""
    f = np.asarray(force, dtype=float)
    n = f.size
    if n < min_periods * MIN_PERIOD_SAMPLES:
        return 0, 0, 0

    def broadband(start: int, P: int) -> bool:
        seg = f[start:start + P]
        power = np.abs(np.fft.rfft(seg - seg.mean()))[1:] ** 2
        return bool(power.size > 0 and np.count_nonzero(power >= 1e-2 * power.max()) >= MIN_PARTIAL_HARMONICS)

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
        s, periods = periodic_run(head, P, atol)
        # On a cut prefix the run must reach its end (a periodic record goes on beyond it; the
        # coverage is checked over the whole record below); on a whole record, the coverage.
        fills = s + (periods + 1) * P >= m if n > m else enough(s, P, periods, m)
        if periods >= min_periods and fills and periods * P > best[2] * best[0]:
            best = (P, s, periods)
    if best[0] and n > m:  # verify the prefix's candidate over the whole record
        s, periods = periodic_run(f, best[0], atol)
        best = (best[0], s, periods)
    if best[2] < min_periods or not enough(best[1], best[0], best[2], n):
        return 0, 0, 0
    return best
