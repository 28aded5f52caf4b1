"""Peaks of a sampled curve: the structural mode in |G| w^2 (used for start values and bands)."""

from __future__ import annotations

import numpy as np

__all__ = ["PEAK_PROMINENCE", "find_peaks", "log_grid"]

PEAK_PROMINENCE = np.log(1.6)  # structural peak over the antiresonance in log(|G| w^2)


def log_grid(f_hz: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """log ``values`` on 60 points per decade of ``f_hz``, so that peak tests do not depend on the bins."""
    grid = np.geomspace(f_hz[0], f_hz[-1], max(int(60 * np.log10(f_hz[-1] / f_hz[0])), 8))
    return grid, np.interp(np.log(grid), np.log(f_hz), np.log(np.maximum(values, 1e-300)))


def find_peaks(x, *, prominence: float):
    """Local maxima of ``x`` with at least ``prominence``: ``(indices, {"prominences": ...})``, as
    ``scipy.signal.find_peaks`` gives them (a test checks it), without its 0.9 s import."""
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
