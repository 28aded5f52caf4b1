"""Which ETFE bins a fit may use, and how they are weighted: shared by the full and the reduced fit."""

from __future__ import annotations

import numpy as np

from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse

MODEL_ERROR_FLOOR = 0.02  # rho: relative error floor of the weights


MIN_FIT_BINS = 8


NO_DATA_HINT = ("hint: the force must excite the band and the position must respond to it; raise the "
                "excitation amplitude, lengthen the record or average more trials, or choose --band "
                "where the input has energy")


NO_CONVERGENCE_HINT = ("hint: fit over a band where the response is well above the noise (--band / "
                       "--full-band), raise the excitation level, or fit --model reduced only")


def log_weights(f_hz: np.ndarray) -> np.ndarray:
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


def select_bins(fr: FrequencyResponse, band, trusted: np.ndarray) -> np.ndarray:
    lo, hi = band
    sel = (fr.f_hz >= lo) & (fr.f_hz <= hi) & trusted
    if sel.sum() < MIN_FIT_BINS:
        in_band = int(((fr.f_hz >= lo) & (fr.f_hz <= hi)).sum())
        raise FitError(
            f"only {int(sel.sum())} trustworthy bins with input energy in {lo:g}-{hi:g} Hz "
            f"({in_band} with energy; at least {MIN_FIT_BINS} needed): no excitation in the band?"
        )
    return sel

