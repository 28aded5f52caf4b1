"""The attenuation a cancellation achieves, measured as an independent check measures it.

A(f) = |X(f)| / |X(f) - X_hat(f)|, the paper's Fig. 11: the motion X the output shows and what
is left of it once the filter's prediction X_hat is subtracted. Both come from H1 estimates,
cross-spectrum over auto-spectrum, averaged over records and over frequency at a resolution the
band needs (:func:`resolution_hz`: a tenth of the mode's half-power width, 2 zeta f / 10), not
the record's: a raw record's bins carry their own noise, and A computed on them measures that
noise. The noise left in the cancelled estimate is uncorrelated with the force, so it shrinks as
1 / sqrt(averages) and A tends to the filter's own figure.

Two forms of one estimator:

:func:`welch`
    Logs in the time domain (``teleid verify``): scipy's Welch cross- and auto-spectra with Hann
    segments of 1 / resolution, 50 % overlap, summed over the records.
:func:`banded`
    Record spectra already computed (``teleid fit``'s held-out records): the DFT bins summed over
    bands of the resolution's width and over the records.

The noise ceiling is what a perfect model scores with the same estimator on the same records: with
K effective averages and the raw output's coherence g^2, the noise in the cancelled estimate E has
E|E|^2 = |X|^2 (1 - g^2) / (g^2 K) (Bendat and Piersol, Sec. 9.2), |E| is Rayleigh-distributed,
and the median of |X| / |E| is sqrt(K g^2 / ((1 - g^2) ln 2)). In terms of the output noise's
auto-spectrum P_nn, E|E|^2 = P_nn / (K P_uu): :func:`welch` estimates P_nn from the first cancelled
output, the part of it the force does not explain, because the raw output's incoherent part also
holds the leakage of its deterministic response from segment to segment (the response to one
segment's force rings on into the next), which a perfect filter removes with the rest: on a lightly
damped mode at low noise that leakage, not the noise, set 1 - g^2 (16 times the noise's share, a
ceiling 4 times too low). Over a band, each estimate's A_i = |X_i| / |E_i| has
P(A_i <= a) = exp(-ln 2 c_i^2 / a^2) with c_i its ceiling, so the median a perfect model's band
figure reaches is the a where the mean of those is 1/2 (:func:`median_ceiling`), above the median
of the c_i when they spread (a mode's peak). A figure within :data:`NOISE_LIMITED` of the ceiling
is reported as a lower bound.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "BAND_ESTIMATES",
    "MIN_AVERAGES",
    "NOISE_LIMITED",
    "RESOLUTION_PER_WIDTH",
    "Averaged",
    "Banded",
    "Estimator",
    "attenuation",
    "banded",
    "median_ceiling",
    "resolution_hz",
    "welch",
]

RESOLUTION_PER_WIDTH = 0.1  # the estimate's resolution, as a fraction of the mode's half-power width


BAND_ESTIMATES = 20  # without a mode, the band holds this many estimates


MIN_AVERAGES = 4  # the Welch segments are shortened until the records give at least this many


NOISE_LIMITED = 0.8  # a figure above this fraction of its ceiling is reported as "at least"


HANN_HALF_OVERLAP = 1.0 + 2.0 / 36.0  # variance factor: Hann segments at 50 % overlap correlate by 1/6


@dataclass(frozen=True)
class Estimator:
    """How the spectra were averaged (verify's and fit's JSON ``estimator``)."""

    method: str
    resolution_hz: float
    averages: float  # effective number of averages per estimate (the median over the band)

    def to_dict(self) -> dict:
        return {"method": self.method, "resolution_hz": float(self.resolution_hz), "averages": float(self.averages)}


def resolution_hz(band_hz: Sequence[float], mode_hz: float | None = None, damping_ratio: float | None = None) -> float:
    """The resolution an attenuation over ``band_hz`` needs: a tenth of the mode's half-power width
    2 zeta f when the mode is known, never coarser than a twentieth of the band."""
    lo, hi = float(band_hz[0]), float(band_hz[1])
    out = (hi - lo) / BAND_ESTIMATES
    if mode_hz is not None and damping_ratio is not None and np.isfinite(mode_hz * damping_ratio) \
            and mode_hz * damping_ratio > 0:
        out = min(out, RESOLUTION_PER_WIDTH * 2.0 * damping_ratio * mode_hz)
    return float(out)


def attenuation(raw, cancelled) -> np.ndarray:
    """A = |raw| / |cancelled| (inf where the cancellation is perfect)."""
    raw = np.abs(np.asarray(raw))
    cancelled = np.abs(np.asarray(cancelled))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(cancelled > 0, raw / np.where(cancelled > 0, cancelled, 1.0), np.inf)


@dataclass(frozen=True)
class Averaged:
    """H1 estimates on one grid: the raw output's and each cancelled output's, with the raw output's
    coherence and the effective number of averages of each estimate.

    Attributes
    ----------
    f_hz : (n,)
    raw : (n,) complex
        H1 of the output.
    cancelled : (k, n) complex
        H1 of each cancelled output (the output less a prediction).
    coherence : (n,)
        Of the raw output.
    averages : (n,)
    estimator : Estimator
    input_power : (n,) or None
        The force's auto-spectrum summed over the records (where the force has energy).
    noise_power : (n,) or None
        The output noise's auto-spectrum summed over the records: the part of the first cancelled
        output the force does not explain (None: the ceiling takes the raw output's coherence).
    """

    f_hz: np.ndarray
    raw: np.ndarray
    cancelled: np.ndarray
    coherence: np.ndarray
    averages: np.ndarray
    estimator: Estimator
    input_power: np.ndarray | None = None
    noise_power: np.ndarray | None = None

    def attenuation(self, i: int = 0) -> np.ndarray:
        return attenuation(self.raw, self.cancelled[i])

    def ceiling(self) -> np.ndarray:
        """Per estimate, the median attenuation a perfect model reaches (module docstring)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.noise_power is not None and self.input_power is not None:
                signal = np.abs(self.raw) ** 2 * self.input_power
                return np.sqrt(self.averages * signal / (np.maximum(self.noise_power, 0.0) * np.log(2.0)))
            g2 = np.clip(self.coherence, 0.0, 1.0)
            return np.sqrt(self.averages * g2 / ((1.0 - g2) * np.log(2.0)))


def median_ceiling(ceilings) -> float:
    """The median over a band of the attenuation a perfect model reaches, from each estimate's ceiling
    c_i (:meth:`Averaged.ceiling`): the a with mean_i exp(-ln 2 c_i^2 / a^2) = 1/2 (module
    docstring), by bisection in log a; inf when at most half the c_i are finite, nan without any."""
    c = np.asarray(ceilings, dtype=float)
    c = c[~np.isnan(c)]
    finite = c[np.isfinite(c)]
    if c.size == 0:
        return float("nan")
    if finite.size <= c.size / 2:
        return float("inf")

    def share_below(log_a: float) -> float:
        with np.errstate(over="ignore"):
            return float(np.sum(np.exp(-np.log(2.0) * (finite / np.exp(log_a)) ** 2)) / c.size)

    lo, hi = np.log(max(finite.min(), 1e-300)), np.log(max(finite.max(), 1e-300))
    while share_below(hi) < 0.5:
        hi += np.log(2.0)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if share_below(mid) < 0.5 else (lo, mid)
    return float(np.exp(0.5 * (lo + hi)))


def _segment(n: int, records: int, fs_hz: float, resolution: float) -> int:
    """Welch's segment length: 1 / resolution, at most the record, shortened until the records
    give MIN_AVERAGES segments."""
    nperseg = int(min(n, max(8, round(fs_hz / resolution))))
    while nperseg > 8 and records * (1 + (n - nperseg) // (nperseg - nperseg // 2)) < MIN_AVERAGES:
        nperseg = int(nperseg * 0.8)
    return nperseg


def welch(force, outputs: Sequence, fs_hz: float, resolution: float) -> Averaged:
    """H1 of ``outputs[0]`` (raw) and of each further output (cancelled) against ``force``, all (R, n),
    from Welch spectra (Hann, 50 % overlap, scipy's defaults otherwise) summed over the R records."""
    from scipy.signal import csd
    from scipy.signal import welch as psd

    F = np.atleast_2d(np.asarray(force, dtype=float))
    Y = [np.atleast_2d(np.asarray(y, dtype=float)) for y in outputs]
    R, n = F.shape
    nperseg = _segment(n, R, fs_hz, resolution)
    f, puu = psd(F, fs=fs_hz, nperseg=nperseg, axis=-1)
    puu = puu.sum(axis=0)
    cross = [csd(F, y, fs=fs_hz, nperseg=nperseg, axis=-1)[1].sum(axis=0) for y in Y]
    pyy = psd(Y[0], fs=fs_hz, nperseg=nperseg, axis=-1)[1].sum(axis=0)
    noise = None
    if len(Y) > 1:  # the first cancelled output less what the force explains in it
        noise = psd(Y[1], fs=fs_hz, nperseg=nperseg, axis=-1)[1].sum(axis=0) - np.abs(cross[1]) ** 2 / puu
    segments = 1 + (n - nperseg) // (nperseg - nperseg // 2)
    k = R * segments / (HANN_HALF_OVERLAP if segments > 1 else 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        coherence = np.abs(cross[0]) ** 2 / (puu * pyy)
        h1 = [c / puu for c in cross]
    estimator = Estimator("welch-h1", fs_hz / nperseg, k)
    return Averaged(f, h1[0], np.array(h1[1:]), coherence, np.full(f.size, k), estimator, puu, noise)


@dataclass(frozen=True)
class Banded:
    """Record spectra summed over bands of one width: per record r and band j the sums of X U*,
    |U|^2 and |X|^2 and of each prediction's residual (X - X_hat) U*, and the bins summed.

    :meth:`pooled` sums the records too: H1 over every record, the estimate of one prediction that
    serves all of them (a filter on held-out logs). :meth:`held_out` keeps each record's own: where
    each record is predicted by a model fitted to the others, their residuals must not be summed
    (to first order the folds' deviations from the all-records model sum to zero, and the pooled
    figure is the in-sample one); the figure combines the records' estimates by their power.
    """

    f_hz: np.ndarray  # (nb,) the bands' mean bin frequency
    s_xu: np.ndarray  # (R, nb)
    s_uu: np.ndarray  # (R, nb)
    s_xx: np.ndarray  # (R, nb)
    s_res: np.ndarray  # (k, R, nb)
    bins: np.ndarray  # (nb,) bins per band and record
    resolution_hz: float

    def pooled(self) -> Averaged:
        xu, uu, xx = self.s_xu.sum(axis=0), self.s_uu.sum(axis=0), self.s_xx.sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            coherence = np.abs(xu) ** 2 / (uu * xx)
            cancelled = self.s_res.sum(axis=1) / uu
        averages = self.bins * self.s_xu.shape[0]
        typical = float(np.median(averages)) if averages.size else 0.0
        estimator = Estimator("band-averaged-h1", self.resolution_hz, typical)
        return Averaged(self.f_hz, xu / uu, cancelled, coherence, averages.astype(float), estimator, uu)

    def held_out(self, i: int = 0) -> np.ndarray:
        """Per band, sqrt(sum_r |S_xu,r|^2 / sum_r |S_res,r|^2): each record's H1 of its output over
        that of its residual, the records weighted by their power."""
        return attenuation(np.sqrt(np.sum(np.abs(self.s_xu) ** 2, axis=0)),
                           np.sqrt(np.sum(np.abs(self.s_res[i]) ** 2, axis=0)))

    def held_out_ceiling(self) -> np.ndarray:
        """Per band, the median :meth:`held_out` of a perfect model: each record's residual is its noise,
        of relative power (1 - g^2) / (g^2 c) for c bins (g^2 the records' pooled coherence); the
        ratio of the sums over R records has the median of R over a Gamma(R) variable
        (R - 1/3 + 0.0232/R, Wilson and Hilferty)."""
        pooled = self.pooled()
        g2 = np.clip(pooled.coherence, 0.0, 1.0)
        R = self.s_xu.shape[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.sqrt(self.bins * g2 / (1.0 - g2) * R / (R - 1.0 / 3.0 + 0.0232 / R))

    @property
    def estimator(self) -> Estimator:
        return Estimator("band-averaged-h1, per held-out record", self.resolution_hz,
                         float(np.median(self.bins)) if self.bins.size else 0.0)


def banded(f_hz, sxu, suu, sxx, counts, residuals: Sequence, band_hz: Sequence[float], resolution: float
           ) -> Banded:
    """Record spectra summed over bands of width ``resolution`` across ``band_hz``: ``sxu``, ``suu``,
    ``sxx`` (R, n) the records' sums over each bin (or group of ``counts`` bins) of X U*, |U|^2 and
    |X|^2, ``residuals`` each (R, n) the sums of (X - X_hat) U* of one prediction. Bands without a
    bin are left out."""
    f = np.asarray(f_hz, dtype=float)
    lo, hi = float(band_hz[0]), float(band_hz[1])
    sel = (f >= lo) & (f <= hi)
    spacing = float(np.min(np.diff(f))) if f.size > 1 else resolution
    width = max(resolution, spacing)
    bands, inverse = np.unique(np.floor((f[sel] - lo) / width).astype(int), return_inverse=True)

    def summed(a):
        a = np.atleast_2d(np.asarray(a))[:, sel]
        out = np.zeros((a.shape[0], bands.size), dtype=a.dtype)
        for r in range(a.shape[0]):
            np.add.at(out[r], inverse, a[r])
        return out

    counts = summed(np.asarray(counts, dtype=float))[0]
    centre = summed(f)[0] / np.bincount(inverse, minlength=bands.size)
    return Banded(centre, summed(sxu), summed(suu), summed(sxx), np.array([summed(r) for r in residuals]),
                  counts, width)
