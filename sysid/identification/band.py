"""The reduced model's default band, from the data: around the dominant structural mode (paper Sec. 4).

The mode is a peak of |G| w^2 (the smoothed ETFE times w^2, 1/m above the modes whatever the
excitation or sensor) on a log grid of 60 points per decade. The most prominent peak with an
antiresonance below it is preferred (a two-mass device's structural mode; the hand's, seen against
the deep antiresonance, is often more prominent) when its peak reaches STRUCTURAL_LEVEL of the
highest peak: a small mode above the device's (a second mode at -30 dB in |G| w^2) has a deep
antiresonance below it too, the sum of two modes of opposite phase, but it is not the one the
cancellation must capture. (Measured: on every two-mass rig and fixture the structural peak is the
highest; such a second mode's peak is 0.42-0.07 of the device's.) A peak lies an octave above the lowest usable
bin with MIN_BINS_BELOW_PEAK bins below it: drift and closed-loop effects make bumps near the
bottom (a real axis: 9 times its lowest bin, 4 bins below), while an AC-coupled sensor can leave a
real mode at 9 times its lowest bin with a hundred below.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.bins import MIN_FIT_BINS, NO_DATA_HINT
from sysid.identification.peaks import find_peaks, log_grid

__all__ = ["BAND_HIGH_FACTOR", "BAND_LOW_FACTOR", "BandChoice", "DominantMode", "dominant_mode", "reduced_band"]

BAND_LOW_FACTOR = 0.8  # the sign-constrained band's edges, times the full model's structural resonance
BAND_HIGH_FACTOR = 3.0
SINGLE_MODE_FACTORS = (0.5, 4.0)  # a single mode's band, times its peak frequency
MIN_BAND_RATIO = 2.0  # at least an octave
PEAK_PROMINENCE = np.log(1.3)  # any peak of |G| w^2 on the log grid
STRUCTURAL_PROMINENCE = np.log(1.6)  # a structural peak and the antiresonance below it
STRUCTURAL_LEVEL = 0.7  # a structural peak preferred only where |G| w^2 reaches this share of the highest peak's
MIN_PEAK_OVER_BOTTOM = 2.0  # a peak lies at least an octave above the lowest usable bin ...
MIN_BINS_BELOW_PEAK = 16  # ... with at least this many usable bins below it


@dataclass(frozen=True)
class DominantMode:
    """The dominant resonance: ``frequency_hz`` NaN when none, ``structural`` with an antiresonance below."""

    frequency_hz: float
    prominence: float
    structural: bool

    @property
    def found(self) -> bool:
        return bool(np.isfinite(self.frequency_hz))


@dataclass(frozen=True)
class BandChoice:
    """A fit band [Hz] and the reason it was chosen, in words for the summary."""

    band_hz: tuple[float, float]
    reason: str


def dominant_mode(fr: FrequencyResponse, usable: np.ndarray) -> DominantMode:
    """The dominant structural mode of ``fr`` over the ``usable`` bins (module docstring)."""
    none = DominantMode(float("nan"), 0.0, False)
    f = fr.f_hz[usable]
    if f.size < MIN_FIT_BINS or f[-1] <= f[0] * 1.5:
        return none
    H = np.abs(fr.response[usable]) * (2 * np.pi * f) ** 2
    grid, logH = log_grid(f, H)
    j = np.clip(np.searchsorted(f, grid), 1, f.size - 1)
    in_gap = (f[j] / f[j - 1]) > 1.1
    peaks, props = find_peaks(logH, prominence=PEAK_PROMINENCE)
    below = np.searchsorted(f, grid[peaks])
    keep = ~in_gap[peaks] & (grid[peaks] >= MIN_PEAK_OVER_BOTTOM * f[0]) & (below >= MIN_BINS_BELOW_PEAK)
    peaks, prominence = peaks[keep], props["prominences"][keep]
    if peaks.size == 0:
        return none
    dips, _ = find_peaks(-logH, prominence=STRUCTURAL_PROMINENCE)
    structural = np.array([bool(np.any(dips < p)) for p in peaks]) & (prominence >= STRUCTURAL_PROMINENCE) \
        & (logH[peaks] >= np.max(logH[peaks]) + np.log(STRUCTURAL_LEVEL))
    candidates = np.flatnonzero(structural) if structural.any() else np.arange(peaks.size)
    i = int(candidates[np.argmax(prominence[candidates])])
    return DominantMode(float(grid[peaks[i]]), float(prominence[i]), bool(structural[i]))


def reduced_band(fr: FrequencyResponse, usable: np.ndarray, mode: DominantMode, *,
                 structural_hz: float | None = None) -> BandChoice:
    """The band over the ``usable`` bins (0.8-3 x a structural mode, ``structural_hz`` when a supported full
    model gives it; 0.5-4 x a single mode; else the top decade), at least an octave; FitError below MIN_FIT_BINS."""
    f = fr.f_hz[usable]
    if f.size < MIN_FIT_BINS:
        raise FitError(f"only {f.size} usable bins in the ETFE (at least {MIN_FIT_BINS} needed); {NO_DATA_HINT}")
    if structural_hz is not None:
        lo, hi = _octave(BAND_LOW_FACTOR * structural_hz, BAND_HIGH_FACTOR * structural_hz, f)
        return BandChoice((lo, hi), f"{BAND_LOW_FACTOR:g}-{BAND_HIGH_FACTOR:g} x the full model's structural "
                                    f"resonance {structural_hz:.4g} Hz (Eq. 6's sign rule holds there)")
    if mode.found:
        # a structural peak has its antiresonance below: the two-mass band keeps clear of it
        factors = (BAND_LOW_FACTOR, BAND_HIGH_FACTOR) if mode.structural else SINGLE_MODE_FACTORS
        lo, hi = _octave(factors[0] * mode.frequency_hz, factors[1] * mode.frequency_hz, f)
        kind = "structural peak (antiresonance below)" if mode.structural else "resonance peak"
        return BandChoice((lo, hi), f"{factors[0]:g}-{factors[1]:g} x the dominant "
                                    f"{kind} of |G| w^2 at {mode.frequency_hz:.4g} Hz")
    lo, hi = _octave(f[-1] / 10, f[-1], f)
    return BandChoice((lo, hi), "no resonance peak in |G| w^2: the top decade of the usable data, where the "
                                "crossover lies")


def _octave(lo: float, hi: float, f: np.ndarray) -> tuple[float, float]:
    """[lo, hi] clipped to [f[0], f[-1]], widened to MIN_BAND_RATIO where there is room."""
    lo, hi = max(lo, float(f[0])), min(hi, float(f[-1]))
    if hi / lo < MIN_BAND_RATIO:
        if lo <= f[0] * (1 + 1e-9):
            hi = min(lo * MIN_BAND_RATIO, float(f[-1]))
        else:
            lo = max(hi / MIN_BAND_RATIO, float(f[0]))
    return float(lo), float(hi)
