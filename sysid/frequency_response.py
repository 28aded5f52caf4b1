"""The empirical frequency response: what the ETFE produces and the fits, verify, plots and files use."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ESTIMATORS", "INTERSAMPLE", "LEAKAGE_METHODS", "FrequencyResponse"]

ESTIMATORS = ("etfe", "h1")  # the paper's mean of DFT ratios, or cross- over auto-spectrum


LEAKAGE_METHODS = ("transient", "line", "none")  # for a non-periodic record; "periodic" otherwise


INTERSAMPLE = ("zoh", "bl")  # force held by a DAC (teleid logs), or band-limited and sampled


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

    @property
    def df_hz(self) -> float:
        """Bin spacing [Hz]."""
        return self.sample_rate_hz / self.record_samples

    def to_dict(self) -> dict:
        """MODEL.json's ``etfe`` section: how the estimate was made, and its bins' extent."""
        return {"estimator": self.estimator, "smooth_bins": self.smooth_bins, "log_smooth": self.log_smooth,
                "leakage": self.leakage, "n_records": self.n_trials, "n_bins": int(self.f_hz.size),
                "period_samples": self.period_samples, "intersample": self.intersample,
                "f_hz": [float(self.f_hz[0]), float(self.f_hz[-1])]}

