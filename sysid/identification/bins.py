"""The ETFE bins a fit uses, in one container (:class:`Bins`), and which bins may be used.

A fit compares a model with the unsmoothed trial mean (``raw_response``) over the usable bins of
its band (:func:`usable_bins`), weighted by 1/sigma_k; the robust weights (:meth:`Bins.weight`) add
a floor rho |G_k| for model error (rho = MODEL_ERROR_FLOOR of the smoothed magnitude, so that a bin
made small by noise gains no weight) and log-frequency weights, so that every decade weighs the same.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sysid.checks import check_band
from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse, RecordSpectra

__all__ = ["MIN_FIT_BINS", "MODEL_ERROR_FLOOR", "NO_CONVERGENCE_HINT", "NO_DATA_HINT", "OUTPUT_ORDER", "Bins",
           "log_weights", "relative_rms", "trusted_bins", "usable_bins"]

MIN_FIT_BINS = 8
MODEL_ERROR_FLOOR = 0.02  # rho of the robust weights
SIGMA_FLOOR = 1e-9  # of |G|: a numerical floor only (noise-free data), far below any measured error
OUTPUT_ORDER = {"position": 0, "velocity": 1, "acceleration": 2}
NO_DATA_HINT = ("hint: the force must excite the band and the position must respond to it; raise the "
                "excitation amplitude, lengthen the record or average more trials, or choose --band "
                "where the input has energy")
NO_CONVERGENCE_HINT = ("hint: fit over a band where the response is well above the noise (--band / "
                       "--full-band), raise the excitation level, or fit --model reduced only")
MIN_POWER_FRACTION = 1e-3  # usable_bins: input power against the median of the upper half
MAX_FRACTION_OF_RATE = 0.45  # usable_bins: the highest usable bin, as a fraction of the sample rate


def log_weights(f_hz: np.ndarray) -> np.ndarray:
    """w_k = (f_{k+1} - f_{k-1}) / (2 f_k), normalised to mean 1 (end bins mirrored)."""
    f = np.asarray(f_hz, dtype=float)
    if f.size < 2:
        return np.ones_like(f)
    edges = np.empty(f.size + 1)
    edges[1:-1] = 0.5 * (f[1:] + f[:-1])
    edges[0] = f[0] - (edges[1] - f[0])
    edges[-1] = f[-1] + (f[-1] - edges[-2])
    w = np.diff(edges) / f
    return w / w.mean()


def relative_rms(model, data, magnitude, w) -> float:
    """sqrt(sum w |model - data|^2 / |data_smoothed|^2 / sum w): error relative to the response."""
    return float(np.sqrt(np.sum(w * np.abs(model - data) ** 2 / magnitude**2) / np.sum(w)))


def trusted_bins(fr: FrequencyResponse, *, min_coherence: float = 0.5,
                 max_relative_uncertainty: float = 0.3) -> np.ndarray:
    """Bins with bounded coherence and error and, unless periodic, 3 cycles in the record."""
    rel = fr.uncertainty / np.maximum(np.abs(fr.raw_response), 1e-300)
    ok = rel <= max_relative_uncertainty
    ok &= np.where(np.isnan(fr.coherence), True, fr.coherence >= min_coherence)
    ok &= np.isfinite(fr.raw_response)
    if fr.leakage != "periodic" and fr.record_samples:
        ok &= fr.f_hz >= 3 * fr.df_hz * (1 - 1e-9)
    return ok


def usable_bins(fr: FrequencyResponse) -> np.ndarray:
    """The bins that may steer a fit: :func:`trusted_bins` with an input power of MIN_POWER_FRACTION of
    the better-excited half's median (not a random signal's nulls, a sweep's ends, an AC-coupled
    sensor's dead band), below MAX_FRACTION_OF_RATE of the sample rate (anti-alias roll-off, the
    hold's sinc null). The relative error may reach 30 %: the full model's start comes from the small,
    noisy antiresonance."""
    ok = trusted_bins(fr)
    power = fr.input_power
    ok &= power >= MIN_POWER_FRACTION * np.median(power[power >= np.quantile(power, 0.5)])
    ok &= fr.f_hz <= MAX_FRACTION_OF_RATE * fr.sample_rate_hz
    return ok


@dataclass(frozen=True)
class Bins:
    """The ETFE bins one fit uses (arrays of equal length), with the log's sampling."""

    f_hz: np.ndarray
    response: np.ndarray  # the unsmoothed position-normalised ETFE [m/N]
    sigma: np.ndarray  # its 1-sigma error, floored at SIGMA_FLOOR |G| for noise-free data
    smoothed: np.ndarray  # the smoothed ETFE (starts, peak tests, the sign rule)
    coherence: np.ndarray  # NaN where undefined
    band_hz: tuple[float, float]  # the band the bins were taken from (the sensor filters' bounds)
    fs_hz: float
    intersample: str = "zoh"
    output_order: int = 0  # the sensor's derivative order
    smooth_bins: int = 1  # the ETFE's smoothing window
    records: RecordSpectra | None = None  # the records' own spectra (held-out prediction)
    f_spread: np.ndarray | None = None  # the spread of the frequencies a thinned bin averages

    @classmethod
    def of(cls, fr: FrequencyResponse, band_hz=None, usable: np.ndarray | None = None) -> Bins:
        """The usable bins of ``fr`` in ``band_hz`` (default: all); FitError with fewer than MIN_FIT_BINS."""
        ok = usable_bins(fr) if usable is None else np.asarray(usable, dtype=bool)
        if band_hz is None:
            band_hz = (float(fr.f_hz[ok][0]), float(fr.f_hz[ok][-1])) if ok.sum() else (0.0, 0.0)
        if ok.sum() < MIN_FIT_BINS:
            raise FitError(f"only {int(ok.sum())} usable bins in the ETFE (at least {MIN_FIT_BINS} needed); "
                           f"{NO_DATA_HINT}")
        lo, hi = check_band(band_hz, fr.sample_rate_hz)
        sel = ok & (fr.f_hz >= lo) & (fr.f_hz <= hi)
        if sel.sum() < MIN_FIT_BINS:
            in_band = int(((fr.f_hz >= lo) & (fr.f_hz <= hi)).sum())
            raise FitError(f"only {int(sel.sum())} trustworthy bins with input energy in {lo:g}-{hi:g} Hz "
                           f"({in_band} with energy; at least {MIN_FIT_BINS} needed): no excitation in the band?")
        return cls(f_hz=fr.f_hz[sel], response=fr.raw_response[sel],
                   sigma=np.maximum(fr.uncertainty[sel], SIGMA_FLOOR * np.abs(fr.response[sel])),
                   smoothed=fr.response[sel], coherence=fr.coherence[sel], band_hz=(lo, hi), fs_hz=fr.sample_rate_hz,
                   intersample=fr.intersample, output_order=OUTPUT_ORDER[fr.output_kind],
                   smooth_bins=max(fr.smooth_bins, 1),
                   records=None if fr.records is None else fr.records.subset(sel),
                   f_spread=None if fr.f_spread_hz is None else fr.f_spread_hz[sel])

    @property
    def n(self) -> int:
        return int(self.f_hz.size)

    @property
    def log_weight(self) -> np.ndarray:
        return log_weights(self.f_hz)

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.smoothed)

    @property
    def floored_sigma(self) -> np.ndarray:
        """sqrt(sigma^2 + (rho |G_smoothed|)^2): the error a model may make before it misfits."""
        return np.sqrt(self.sigma**2 + (MODEL_ERROR_FLOOR * self.magnitude) ** 2)

    def weight(self, kind: str) -> np.ndarray:
        """The residual's weights: "sigma", 1/sigma_k; "robust", sqrt(w_k) / floored_sigma_k (w_k log-frequency)."""
        if kind == "sigma":
            return 1.0 / self.sigma
        return np.sqrt(self.log_weight) / self.floored_sigma

    def subset(self, mask, band_hz=None) -> Bins:
        m = np.asarray(mask)
        return replace(self, f_hz=self.f_hz[m], response=self.response[m], sigma=self.sigma[m],
                       smoothed=self.smoothed[m], coherence=self.coherence[m],
                       band_hz=self.band_hz if band_hz is None else (float(band_hz[0]), float(band_hz[1])),
                       records=None if self.records is None else self.records.subset(m),
                       f_spread=None if self.f_spread is None else self.f_spread[m])

    def thinned(self, max_bins: int) -> Bins:
        """At most ``max_bins`` log-spaced bins for comparing structures (``f_spread`` dropped)."""
        if self.n <= max_bins:
            return replace(self, f_spread=None)
        pick = np.unique(np.searchsorted(self.f_hz, np.geomspace(self.f_hz[0], self.f_hz[-1], max_bins)))
        keep = np.zeros(self.n, dtype=bool)
        keep[np.clip(pick, 0, self.n - 1)] = True
        return replace(self.subset(keep), f_spread=None)
