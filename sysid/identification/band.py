"""The reduced model's default band, from the data: around the dominant structural mode (paper Sec. 4).

The mode is found in |G| w^2 (G the smoothed position-normalised ETFE), which tends to 1/m above
the modes, so a resonance stands out as a peak whatever the excitation or the sensor was: sweeps
up or down, linear or log, random binary, multisines and noise all give the same G. The curve is
resampled to 60 points per decade over the usable bins (:func:`sysid.identification.bins.usable_bins`;
grid points inside gaps wider than 10 % are not candidates), peaks need a prominence of ln 1.3, and
the most prominent peak that has an antiresonance (a dip of prominence ln 1.6) below it and is
itself ln 1.6 prominent is preferred: that is the structural mode of a two-mass device, while the
hand's mode below it, measured against the deep antiresonance, is often the more prominent one.
A peak must lie an octave above the lowest usable bin with at least 16 usable bins below it:
near the bottom of the data drift and closed-loop effects make bumps that are not modes (a real closed-loop
positioning axis shows one at 1.4 Hz, 9 times its lowest bin but with 4 bins below it, from its position controller),
while an AC-coupled sensor's masked dead band can leave a real mode at 9 times the lowest usable
bin with a hundred bins below it.

The band is then (:func:`reduced_band`):

* with a supported full model, BAND_LOW_FACTOR x f_res to BAND_HIGH_FACTOR x f_res (0.8-3: the
  sign-constrained fit's band, see :mod:`sysid.identification.reduced_fit`);
* for a single mode, 0.5-4 x f_peak, where one mass-spring-damper holds, or 0.8-3 x a structural
  peak (an antiresonance below it: a two-mass device whose full model the data do not support);
* without a resonance, the top decade of the usable data, where the crossover lies;

each clipped to the usable bins and widened to at least an octave on the side that has room.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.bins import MIN_FIT_BINS, NO_DATA_HINT
from sysid.identification.peaks import find_peaks

__all__ = ["BAND_HIGH_FACTOR", "BAND_LOW_FACTOR", "BandChoice", "DominantMode", "dominant_mode", "reduced_band"]

BAND_LOW_FACTOR = 0.8  # the sign-constrained band's edges, times the full model's structural resonance


BAND_HIGH_FACTOR = 3.0


SINGLE_MODE_FACTORS = (0.5, 4.0)  # a single mode's band, times its peak frequency


MIN_BAND_RATIO = 2.0  # at least an octave


PEAK_PROMINENCE = np.log(1.3)  # any peak of |G| w^2 on the log grid


STRUCTURAL_PROMINENCE = np.log(1.6)  # a structural peak and the antiresonance below it


MIN_PEAK_OVER_BOTTOM = 2.0  # a peak lies at least an octave above the lowest usable bin ...


MIN_BINS_BELOW_PEAK = 16  # ... with at least this many usable bins below it


@dataclass(frozen=True)
class DominantMode:
    """The dominant resonance of the ETFE (:func:`dominant_mode`).

    ``frequency_hz`` is NaN when there is none; ``structural`` says whether an antiresonance lies
    below it (a two-mass device's structural mode)."""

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
    grid = np.geomspace(f[0], f[-1], max(int(60 * np.log10(f[-1] / f[0])), 8))
    logH = np.interp(np.log(grid), np.log(f), np.log(np.maximum(H, 1e-300)))
    j = np.clip(np.searchsorted(f, grid), 1, f.size - 1)
    in_gap = (f[j] / f[j - 1]) > 1.1
    peaks, props = find_peaks(logH, prominence=PEAK_PROMINENCE)
    below = np.searchsorted(f, grid[peaks])
    keep = ~in_gap[peaks] & (grid[peaks] >= MIN_PEAK_OVER_BOTTOM * f[0]) & (below >= MIN_BINS_BELOW_PEAK)
    peaks, prominence = peaks[keep], props["prominences"][keep]
    if peaks.size == 0:
        return none
    dips, _ = find_peaks(-logH, prominence=STRUCTURAL_PROMINENCE)
    structural = np.array([bool(np.any(dips < p)) for p in peaks]) & (prominence >= STRUCTURAL_PROMINENCE)
    candidates = np.flatnonzero(structural) if structural.any() else np.arange(peaks.size)
    i = int(candidates[np.argmax(prominence[candidates])])
    return DominantMode(float(grid[peaks[i]]), float(prominence[i]), bool(structural[i]))


def reduced_band(fr: FrequencyResponse, usable: np.ndarray, mode: DominantMode, *,
                 structural_hz: float | None = None) -> BandChoice:
    """The reduced model's default band (module docstring).

    Parameters
    ----------
    fr : FrequencyResponse
    usable : (n,) bool
        The usable bins of ``fr``.
    mode : DominantMode
        From :func:`dominant_mode`.
    structural_hz : float, optional
        The supported full model's structural resonance: the sign-constrained band around it.

    Raises
    ------
    FitError
        Fewer than :data:`MIN_FIT_BINS` usable bins.
    """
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
    """[lo, hi] clipped to the usable range [f[0], f[-1]], widened to MIN_BAND_RATIO where there is room."""
    lo, hi = max(lo, float(f[0])), min(hi, float(f[-1]))
    if hi / lo < MIN_BAND_RATIO:
        if lo <= f[0] * (1 + 1e-9):
            hi = min(lo * MIN_BAND_RATIO, float(f[-1]))
        else:
            lo = max(hi / MIN_BAND_RATIO, float(f[0]))
    return float(lo), float(hi)
