"""Which ETFE bins a fit may use, and how they are weighted: shared by the full and the reduced fit.

A fit compares a model with the unsmoothed trial mean ``raw_response`` over the trustworthy bins of
its band (:func:`trusted_bins`, :func:`fit_bins`), each bin weighted by

    w_k / (sigma_k^2 + (rho |G_k|)^2),

sigma_k the ETFE's standard error, rho = :data:`MODEL_ERROR_FLOOR` a floor for model error (relative
to the smoothed magnitude, so that a bin made small by noise gains no weight), and
w_k = (f_{k+1} - f_{k-1}) / (2 f_k) (:func:`log_weights`) so that every decade weighs the same however
many bins it has.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.checks import check_band
from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse

__all__ = [
    "MIN_FIT_BINS",
    "MODEL_ERROR_FLOOR",
    "NO_CONVERGENCE_HINT",
    "NO_DATA_HINT",
    "FitBins",
    "fit_bins",
    "log_weights",
    "relative_rms",
    "select_bins",
    "trusted_bins",
    "usable_bins",
]

MODEL_ERROR_FLOOR = 0.02  # rho: relative error floor of the weights


MIN_FIT_BINS = 8


NO_DATA_HINT = ("hint: the force must excite the band and the position must respond to it; raise the "
                "excitation amplitude, lengthen the record or average more trials, or choose --band "
                "where the input has energy")


NO_CONVERGENCE_HINT = ("hint: fit over a band where the response is well above the noise (--band / "
                       "--full-band), raise the excitation level, or fit --model reduced only")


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
    """Bins whose estimate can be believed: coherence (where known) and standard error bounded,
    and, for a non-periodic record, at least 3 cycles in the record (bins k >= 3): below that the
    transient and the response cannot be told apart (the local windows are one-sided and the
    sweep reaches those frequencies only in its last cycles)."""
    rel = fr.uncertainty / np.maximum(np.abs(fr.raw_response), 1e-300)
    ok = rel <= max_relative_uncertainty
    coh = fr.coherence
    ok &= np.where(np.isnan(coh), True, coh >= min_coherence)
    ok &= np.isfinite(fr.raw_response)
    if fr.leakage != "periodic" and fr.record_samples:
        ok &= fr.f_hz >= 3 * fr.df_hz * (1 - 1e-9)
    return ok


MIN_POWER_FRACTION = 1e-3  # usable_bins: input power against the median of the upper half


MAX_FRACTION_OF_RATE = 0.45  # usable_bins: the highest usable bin, as a fraction of the sample rate


def usable_bins(fr: FrequencyResponse) -> np.ndarray:
    """The bins that may steer a chain fit: :func:`trusted_bins` with input energy, below 0.45 fs.

    Besides the trusted-bin rules (coherence >= 0.5 where defined, standard error <= 30 % of |G|,
    at least 3 cycles per non-periodic record), a bin needs an input power of at least
    :data:`MIN_POWER_FRACTION` of the median power of the better-excited half of the bins (a random
    binary signal's spectral nulls, a sweep's unexcited ends, an AC-coupled sensor's dead band below
    its corner, where the output is noise divided by a small input) and must lie below
    :data:`MAX_FRACTION_OF_RATE` of the sample rate (an anti-alias filter's roll-off, the hold's
    sinc null). A 30 % limit on the relative error, not 20 %: the antiresonance of a two-mass device
    is small in |G| and noisy, and its bins are still where the full model's start comes from."""
    ok = trusted_bins(fr)
    power = fr.input_power
    ok &= power >= MIN_POWER_FRACTION * np.median(power[power >= np.quantile(power, 0.5)])
    ok &= fr.f_hz <= MAX_FRACTION_OF_RATE * fr.sample_rate_hz
    return ok


def select_bins(fr: FrequencyResponse, band, trusted: np.ndarray) -> np.ndarray:
    """The trusted bins inside ``band`` (a boolean mask); at least :data:`MIN_FIT_BINS` or FitError."""
    lo, hi = band
    sel = (fr.f_hz >= lo) & (fr.f_hz <= hi) & trusted
    if sel.sum() < MIN_FIT_BINS:
        in_band = int(((fr.f_hz >= lo) & (fr.f_hz <= hi)).sum())
        raise FitError(
            f"only {int(sel.sum())} trustworthy bins with input energy in {lo:g}-{hi:g} Hz "
            f"({in_band} with energy; at least {MIN_FIT_BINS} needed): no excitation in the band?"
        )
    return sel



@dataclass(frozen=True)
class FitBins:
    """What a fit sees of an ETFE over its band (module docstring).

    Attributes
    ----------
    band_hz : (lo, hi)
        The band, checked.
    f_hz, response, smoothed, magnitude : (n,) arrays
        Frequencies [Hz], unsmoothed (``raw_response``) and smoothed response [m/N] and the
        smoothed magnitude of the selected bins.
    sigma : (n,) float
        sqrt(sigma_k^2 + (rho |G_k|)^2), the denominator of the weights.
    log_weight : (n,) float
        :func:`log_weights` of ``f_hz``.
    fs_hz : float
    intersample : {"zoh", "bl"}
    """

    band_hz: tuple[float, float]
    f_hz: np.ndarray
    response: np.ndarray
    smoothed: np.ndarray
    magnitude: np.ndarray
    sigma: np.ndarray
    log_weight: np.ndarray
    fs_hz: float
    intersample: str


def fit_bins(fr: FrequencyResponse, band, trusted: np.ndarray | None = None) -> FitBins:
    """The selected bins of ``fr`` in ``band`` (checked: 0 < lo < hi <= Nyquist) with their weights."""
    band = check_band(band, fr.sample_rate_hz)
    sel = select_bins(fr, band, trusted_bins(fr) if trusted is None else trusted)
    f = fr.f_hz[sel]
    return FitBins(
        band_hz=band,
        f_hz=f,
        response=fr.raw_response[sel],
        smoothed=fr.response[sel],
        magnitude=fr.magnitude[sel],
        sigma=np.sqrt(fr.uncertainty[sel] ** 2 + (MODEL_ERROR_FLOOR * fr.magnitude[sel]) ** 2),
        log_weight=log_weights(f),
        fs_hz=fr.sample_rate_hz,
        intersample=fr.intersample,
    )
