"""How well a model predicts a record it was not fitted to: leave one record out.

With R >= 2 records (trials or periods) each record r is predicted by the model refitted to the
others, e_r(k) = |X_r(k) - M_-r(f_k) U_r(k)|^2 in r's own spectra, against the output noise
nu(k) = sum_r |X_r - G U_r|^2 / (R - 1). The figures: the held-out chi2, mean e_r / nu (about 1
at the noise; its ceiling, the other records' mean as prediction, about R/(R - 1)); rho of
e_r = nu + rho^2 |M U_r|^2 by weighted least squares; the attenuation |X| / |X - X_hat| (Fig. 11)
over a band from each record's band-averaged H1 (:func:`sysid.attenuation.banded`), records
combined by power (summed fold residuals would cancel), under each reading of the chain's split.

The refit is one Gauss-Newton step, M_-r = M + J J^+ w (G_-r - G) / w (parameters at a bound held,
J^+ to RCOND): G_-r differs from G by 1/R of a record's noise, well inside the linear range, and a
weakly determined direction cannot take a wild step. One record gives in-sample figures, never good.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from sysid.attenuation import BAND_ESTIMATES, NOISE_LIMITED, Estimator, attenuation, banded
from sysid.chain import Reading
from sysid.frequency_response import RecordSpectra
from sysid.identification.bins import log_weights
from sysid.identification.etfe import boxcar
from sysid.identification.fit import Fit, bounds
from sysid.identification.uncertainty import jacobian

__all__ = ["NOISE_SMOOTH_BINS", "HeldOut", "attenuations", "fold_predictions", "held_out", "noise_floor",
           "prediction_scores", "systematic_scale"]

NOISE_SMOOTH_BINS = 5  # the output noise's estimate is smoothed over this many bins
RCOND = 1e-6  # the Gauss-Newton step's pseudo-inverse: relative cutoff of the scaled Jacobian's singular values


@dataclass(frozen=True)
class HeldOut:
    """The held-out figures of one model (module docstring)."""

    method: str  # "leave-one-record-out" or "in-sample"
    n_records: int
    chi2: float  # mean per bin
    chi2_ceiling: float  # of the non-parametric prediction
    systematic: float  # rho
    band_hz: tuple[float, float] | None = None  # of the attenuations (None: not computed)
    attenuation: float = float("nan")  # pooled over the records, under the worse reading
    ceiling: float = float("nan")  # its noise ceiling
    per_record: tuple[float, ...] = ()  # each record's own (the worse reading)
    readings: tuple[tuple[str, float], ...] = ()  # the pooled figure under each reading, "as fitted" first
    estimator: Estimator | None = None

    @property
    def noise_limited(self) -> bool:
        return bool(np.isfinite(self.ceiling) and self.attenuation >= NOISE_LIMITED * self.ceiling)

    @property
    def worse_reading(self) -> str:
        return min(self.readings, key=lambda r: r[1])[0] if self.readings else "as fitted"


def noise_floor(heldout: HeldOut) -> float:
    """The held-out chi2 of an exact model: the ceiling less the other records' noise, at most 1."""
    if heldout.n_records >= 2 and np.isfinite(heldout.chi2_ceiling):
        return min(1.0, heldout.chi2_ceiling * (heldout.n_records - 1) / heldout.n_records)
    return 1.0


def systematic_scale(heldout: HeldOut) -> float:
    """The factor on a fit's 1-sigma for the error held-out records show, sqrt(chi2 / noise floor) >= 1."""
    if heldout.method == "in-sample" or not np.isfinite(heldout.chi2):
        return 1.0
    return float(np.sqrt(max(1.0, heldout.chi2 / noise_floor(heldout))))


def held_out(fit: Fit, *, band_hz=None, resolution_hz: float | None = None, readings: Sequence[Reading] = (),
             exported=None) -> HeldOut:
    """The held-out figures of ``fit``, with the attenuations over ``band_hz`` under ``readings``
    of the filter export writes: ``exported`` (n,) its response over the model's as fitted, per bin
    (None: the same)."""
    rec = fit.bins.records
    if rec is None or rec.n_records < 2:
        return _in_sample(fit, band_hz, resolution_hz, readings, exported)
    J, _ = jacobian(fit)
    lb, ub = bounds(fit.structure, fit.bins, fit.context)
    free = ~((fit.theta - lb <= 1e-6 * np.maximum(1.0, np.abs(lb)))
             | (ub - fit.theta <= 1e-6 * np.maximum(1.0, np.abs(ub))))
    predictions = fold_predictions(J[:, free], fit.bins.weight(fit.weights), fit.response(), rec)
    return prediction_scores(rec, fit.bins.f_hz, predictions, band_hz=band_hz, resolution_hz=resolution_hz,
                             readings=readings, exported=exported)


def prediction_scores(rec: RecordSpectra, f_hz, predictions: np.ndarray, *, band_hz=None,
                      resolution_hz: float | None = None, readings: Sequence[Reading] = (),
                      exported=None) -> HeldOut:
    """The figures of given predictions of each record, ``predictions`` (R, n) (or (n,): the same for all)."""
    f = np.asarray(f_hz, dtype=float)
    R = rec.n_records
    M = np.broadcast_to(np.asarray(predictions), rec.sxu.shape)
    G_all = rec.sxu.sum(axis=0) / rec.suu.sum(axis=0)
    others = (rec.sxu.sum(axis=0)[None, :] - rec.sxu) / (rec.suu.sum(axis=0)[None, :] - rec.suu)
    noise = _noise(rec, G_all)
    e_model, e_np = _residual_power(rec, M), _residual_power(rec, others)
    chi2 = float(np.mean(e_model / noise))  # per bin (a group's e and nu both grow with its count)
    chi2_np = float(np.mean(e_np / noise))
    signal = np.abs(M) ** 2 * rec.suu
    w = log_weights(f)[None, :] * signal / noise**2  # inverse variance of e - nu, per decade
    rho = float(np.sqrt(max(np.sum(w * (e_model - noise)) / max(np.sum(w * signal), 1e-300), 0.0)))
    out = HeldOut("leave-one-record-out", R, chi2, chi2_np, rho)
    return out if band_hz is None else attenuations(out, rec, f, M, band_hz, resolution_hz, readings, exported)


def attenuations(scores: HeldOut, rec: RecordSpectra, f: np.ndarray, M: np.ndarray, band_hz,
                 resolution_hz: float | None, readings: Sequence[Reading], exported=None) -> HeldOut:
    """``scores`` with the attenuation figures of the predictions ``M`` (R, n) over ``band_hz``, each
    carried over to the exported filter by ``exported`` (n,) where given."""
    if exported is not None:
        M = M * np.asarray(exported)[None, :]
    lo, hi = float(band_hz[0]), float(band_hz[1])
    resolution = resolution_hz or (hi - lo) / BAND_ESTIMATES
    readings = tuple(readings) or (Reading(),)
    residuals = [rec.sxu - M * r.multiplier(f)[None, :] * rec.suu for r in readings]
    bands = banded(f, rec.sxu, rec.suu, rec.sxx, rec.counts, residuals, (lo, hi), resolution)
    if bands.f_hz.size == 0:
        return scores
    figures = [float(np.median(bands.held_out(i))) for i in range(len(readings))]
    worst = int(np.argmin(figures))
    per_record = tuple(float(np.median(attenuation(np.abs(bands.s_xu[r]), np.abs(bands.s_res[worst, r]))))
                       for r in range(rec.n_records))
    return replace(scores, band_hz=(lo, hi), attenuation=figures[worst],
                   ceiling=float(np.median(bands.held_out_ceiling())), per_record=per_record,
                   readings=tuple(zip([r.label() for r in readings], figures, strict=True)),
                   estimator=bands.estimator)


def fold_predictions(J: np.ndarray, w: np.ndarray, M: np.ndarray, rec: RecordSpectra) -> np.ndarray:
    """M_-r for every record r, one Gauss-Newton step each with the weighted Jacobian ``J`` (2n, P)."""
    G_all = rec.sxu.sum(axis=0) / rec.suu.sum(axis=0)
    others = (rec.sxu.sum(axis=0)[None, :] - rec.sxu) / (rec.suu.sum(axis=0)[None, :] - rec.suu)
    shift = (others - G_all[None, :]) * w[None, :]
    rhs = np.concatenate([shift.real, shift.imag], axis=1).T  # (2n, R)
    if J.shape[1] == 0:
        return np.tile(M, (rec.n_records, 1))
    # a direction the response hardly depends on (a pole far above the band) is not moved by noise
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0] = 1.0
    step = np.linalg.lstsq(J / norms, rhs, rcond=RCOND)[0] / norms[:, None]  # (P_free, R)
    change = (J @ step).T  # weighted, real rows then imaginary rows
    n = M.size
    return M[None, :] + (change[:, :n] + 1j * change[:, n:]) / w[None, :]


def _residual_power(rec: RecordSpectra, M: np.ndarray) -> np.ndarray:
    """sum over each group of |X_r - M U_r|^2, per record (R, n), from the groups' sums."""
    e = rec.sxx - 2.0 * np.real(np.conj(M) * rec.sxu) + np.abs(M) ** 2 * rec.suu
    return np.maximum(e, 0.0)


def _noise(rec: RecordSpectra, G_all: np.ndarray) -> np.ndarray:
    """The output noise power per group, sum_r |X_r - G U_r|^2 / (R - 1), smoothed."""
    # a group of c bins and R records leaves R c - 1 complex degrees of freedom around its one estimate
    per_bin = _residual_power(rec, G_all[None, :]).sum(axis=0) / (rec.n_records * rec.counts - 1)
    h = (NOISE_SMOOTH_BINS - 1) // 2
    smoothed = boxcar(per_bin, np.full(per_bin.size, h)) * rec.counts
    # a noise-free (simulated) record: a floor of 1e-12 of the output's power keeps the ratios finite
    return np.maximum(smoothed, 1e-12 * np.mean(rec.sxx, axis=0) + 1e-300)


def _in_sample(fit: Fit, band_hz, resolution_hz: float | None, readings: Sequence[Reading], exported=None
               ) -> HeldOut:
    """One record: the fit's own chi2 per bin and attenuation."""
    M, f = fit.response(), fit.bins.f_hz
    resid = np.abs(fit.bins.response - M) ** 2
    rho = float(np.sqrt(np.sum(log_weights(f) * np.maximum(resid - fit.bins.sigma**2, 0.0)
                               / np.maximum(np.abs(M) ** 2, 1e-300)) / f.size))
    out = HeldOut("in-sample", 1, fit.chi2 / fit.bins.n, float("nan"), rho)
    rec = fit.bins.records
    if band_hz is None or rec is None:
        return out
    return attenuations(out, rec, f, M[None, :], band_hz, resolution_hz, readings, exported)
