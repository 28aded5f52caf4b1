"""Peaks of a sampled curve: the structural mode in |G| w^2 (used for start values and bands)."""

from __future__ import annotations

import numpy as np

__all__ = ["PEAK_PROMINENCE", "find_peaks"]

PEAK_PROMINENCE = np.log(1.6)  # structural peak over the antiresonance in log(|G| w^2)


def find_peaks(x, *, prominence: float):
    """Local maxima of ``x`` with at least ``prominence``: ``(indices, {"prominences": ...})``.

    The same answer as ``scipy.signal.find_peaks(x, prominence=prominence)`` (tests/
    test_long_records.py checks it on random sequences), in numpy and plain loops over the few
    hundred points of a log-frequency grid: importing scipy.signal costs ~0.9 s (it pulls in
    scipy.stats), more than the rest of a fit of the paper's protocol.

    Notes
    -----
    A peak is a sample above its left neighbour and not below its right one, a flat top counting
    once at its middle (left + right) // 2. Its prominence is x[p] - max(min_left, min_right), the
    minima taken over the stretches on either side up to the first sample higher than x[p] (or the
    end); peaks with prominence >= ``prominence`` are kept.
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    found: list[int] = []
    i = 1
    while i < n - 1:
        if x[i - 1] < x[i]:
            ahead = i + 1
            while ahead < n - 1 and x[ahead] == x[i]:
                ahead += 1
            if x[ahead] < x[i]:
                found.append((i + ahead - 1) // 2)
                i = ahead
        i += 1
    peaks = np.array(found, dtype=int)
    prom = np.empty(peaks.size)
    for j, p in enumerate(peaks):
        higher_left = np.flatnonzero(x[:p] > x[p])
        higher_right = np.flatnonzero(x[p + 1:] > x[p])
        lo = higher_left[-1] + 1 if higher_left.size else 0
        hi = p + 1 + higher_right[0] if higher_right.size else n
        prom[j] = x[p] - max(x[lo:p + 1].min(), x[p:hi].min())
    keep = prom >= prominence
    return peaks[keep], {"prominences": prom[keep]}

