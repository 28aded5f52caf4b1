"""The empirical frequency response: what the ETFE produces and the fits, verify, plots and files use."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ESTIMATORS", "INTERSAMPLE", "LEAKAGE_METHODS", "FrequencyResponse", "RecordSpectra"]

ESTIMATORS = ("etfe", "h1")  # the paper's mean of DFT ratios, or cross- over auto-spectrum


LEAKAGE_METHODS = ("transient", "line", "none")  # for a non-periodic record; "periodic" otherwise


INTERSAMPLE = ("zoh", "bl")  # force held by a DAC (teleid logs), or band-limited and sampled


@dataclass(frozen=True)
class RecordSpectra:
    """Each record's own spectra at the kept bins, for predicting one record from the others.

    Per record r and bin (or group of adjacent bins, :func:`sysid.identification.etfe.thin_response`)
    k, with X the output's and U the force's DFT (leakage removed), both position-normalised
    (X divided by (j w)^n):

    Attributes
    ----------
    sxu : (R, n) complex
        sum over the group of X U*.
    suu : (R, n) float
        sum of |U|^2.
    sxx : (R, n) float
        sum of |X|^2.
    counts : (n,) int
        Bins in each group (1 before thinning).
    """

    sxu: np.ndarray
    suu: np.ndarray
    sxx: np.ndarray
    counts: np.ndarray

    @property
    def n_records(self) -> int:
        return int(self.sxu.shape[0])

    def subset(self, mask) -> RecordSpectra:
        m = np.asarray(mask)
        return RecordSpectra(self.sxu[:, m], self.suu[:, m], self.sxx[:, m], self.counts[m])


@dataclass(frozen=True)
class FrequencyResponse:
    """An empirical frequency response of motion per force, converted to position.

    Attributes
    ----------
    f_hz : (n,) float
        Bin frequencies kept [Hz] (input energy above the threshold, DC and Nyquist excluded).
    response : (n,) complex
        Smoothed estimate [m/N]: ``magnitude * exp(1j * phase)``.
    magnitude, phase : (n,) float
        Smoothed magnitude [m/N] and unwrapped phase [rad].
    uncertainty : (n,) float
        1-sigma standard error of ``raw_response`` [m/N] (spread over records; see :func:`etfe`).
    coherence : (n,) float
        Ordinary coherence over records and smoothing window (NaN where one record and one bin).
    raw_response : (n,) complex
        The unsmoothed complex mean over records (what :mod:`sysid.identification.full_fit` fits).
    input_power : (n,) float
        Mean |F(k)|^2 over records [N^2], unscaled DFT.
    n_trials : int
        Records averaged (trials times periods).
    records : RecordSpectra or None
        The records' own spectra (None where the estimate did not keep them).
    start_reason : str
        Why the kept bins start where they do (empty where not known).
    """

    f_hz: np.ndarray
    response: np.ndarray
    magnitude: np.ndarray
    phase: np.ndarray
    uncertainty: np.ndarray
    coherence: np.ndarray
    raw_response: np.ndarray
    input_power: np.ndarray
    n_trials: int
    sample_rate_hz: float
    estimator: str = "etfe"
    smooth_bins: int = 1
    log_smooth: bool = False
    leakage: str = "transient"
    n_periods: int = 0  # periods per trial averaged (0: not periodic)
    period_samples: int = 0
    output_kind: str = "position"
    record_samples: int = 0  # samples per averaged record (bin spacing fs/record_samples)
    intersample: str = "zoh"  # "zoh": force held by a DAC (teleid logs); "bl": both sampled, band-limited
    records: RecordSpectra | None = field(default=None, repr=False, compare=False)
    start_reason: str = field(default="", compare=False)  # why the kept bins start where they do
    halves: bool = False  # the records are the two halves of one trial (nothing else to hold out)
    # the spread (standard deviation) of the DFT frequencies a thinned bin averages, None: unthinned
    f_spread_hz: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def df_hz(self) -> float:
        """Bin spacing [Hz]."""
        return self.sample_rate_hz / self.record_samples
