"""How well a model predicts a record it was not fitted to: leave one record out.

The structure of both models is chosen, and the cancellation model judged, by prediction on data
the fit did not see. With R >= 2 records (trials, or periods of a periodic excitation) each record
r in turn is held out: the model is refitted to the other records and predicts r. The residual of
the prediction, in the held-out record's own output spectrum,

    e_r(k) = |X_r(k) - M_-r(f_k) U_r(k)|^2,

(X_r, U_r the record's position-normalised output and force DFTs, :class:`sysid.frequency_response.
RecordSpectra`), is compared with the output noise nu(k) = sum_r |X_r - G U_r|^2 / (R - 1) around
the all-records estimate G (per bin: a group of c bins of the thinned ETFE leaves R c - 1 degrees of
freedom around its one estimate; smoothed over 5 bins). Three figures come out:

held-out chi2
    mean over records and bins of e_r / nu: about 1 when the model predicts a new record to its
    noise, whatever the trials' spread; the non-parametric ceiling is the same figure for the mean
    of the other records' spectra as the prediction (about R/(R - 1): it carries their noise).
systematic error rho
    the model's relative error beyond the noise, estimated as a constant rho in e_r = nu + rho^2 |M U_r|^2
    by weighted least squares over the bins (weights the inverse variance of e_r - nu, ~ |M U_r|^2 / nu^2,
    times the log-frequency weights): where the data can show an error, what the trials' spread alone
    cannot (and what a verdict must weigh).
attenuation over a band
    |X| / |X - X_hat| of the paper's Fig. 11, X_hat each record's prediction by the model refitted
    to the others: each record's H1 of its output and of its residual, averaged over bands of the
    resolution the mode needs (:func:`sysid.attenuation.banded`, the estimator ``teleid verify``
    uses on logs), the records combined by power (their residuals are not summed: the folds'
    deviations would cancel), the median over the band; beside it the noise ceiling (what a perfect
    model scores with this estimator on these records), each record's own figure, and the figure
    under every reading of the chain's split (:class:`sysid.chain.Reading`), the worse one the
    headline.

The refit to the other records is one Gauss-Newton step from the all-records solution: the other
records' estimate differs from the all-records one by a fraction 1/R of one record's noise, well
inside the linear range of the fit, so dtheta_-r = J^+ w (G_-r - G) and M_-r = M + J dtheta_-r / w
to the same order (J the weighted Jacobian, w the fit's weights, parameters at a bound held there,
J^+ the pseudo-inverse of the column-scaled J without its singular values below 1e-6 of the
largest). The prediction is taken to first order because a weakly determined direction (a pole far
above the band, traded against the delay) may take a long step that changes the response hardly
at all to first order and wildly beyond it. A test checks it against full
refits. With one record there is nothing to hold out: the figures are then the in-sample ones
(``method == "in-sample"``), said so wherever they are reported, and no verdict on them is good.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from sysid.attenuation import BAND_ESTIMATES, NOISE_LIMITED, Estimator, attenuation, banded
from sysid.chain import Reading
from sysid.frequency_response import RecordSpectra
from sysid.identification.bins import log_weights
from sysid.identification.fit import Fit, bounds

__all__ = ["NOISE_SMOOTH_BINS", "HeldOut", "attenuations", "fold_predictions", "held_out", "noise_floor",
           "prediction_scores", "systematic_scale"]

NOISE_SMOOTH_BINS = 5  # the output noise's estimate is smoothed over this many bins


RCOND = 1e-6  # the Gauss-Newton step's pseudo-inverse: relative cutoff of the scaled Jacobian's singular values


@dataclass(frozen=True)
class HeldOut:
    """The held-out figures of one model (module docstring).

    Attributes
    ----------
    method : {"leave-one-record-out", "in-sample"}
    n_records : int
    chi2, chi2_ceiling : float
        Mean held-out chi2 per bin of the model and of the non-parametric prediction.
    systematic : float
        rho, the model's relative error beyond the noise.
    band_hz : (lo, hi) or None
        The band of the attenuations (None: not computed).
    attenuation : float
        Over the band, pooled over the held-out records, under the worse reading (the headline).
    ceiling : float
        The noise ceiling of that figure.
    per_record : tuple of float
        Each held-out record's own figure (the worse reading).
    readings : tuple of (label, float)
        The pooled figure under each reading, "as fitted" first.
    estimator : Estimator or None
    """

    method: str
    n_records: int
    chi2: float
    chi2_ceiling: float
    systematic: float
    band_hz: tuple[float, float] | None = None
    attenuation: float = float("nan")
    ceiling: float = float("nan")
    per_record: tuple[float, ...] = ()
    readings: tuple[tuple[str, float], ...] = ()
    estimator: Estimator | None = None

    @property
    def noise_limited(self) -> bool:
        return bool(np.isfinite(self.ceiling) and self.attenuation >= NOISE_LIMITED * self.ceiling)

    @property
    def worse_reading(self) -> str:
        return min(self.readings, key=lambda r: r[1])[0] if self.readings else "as fitted"


def noise_floor(heldout: HeldOut) -> float:
    """The held-out chi2 of a model without error: the non-parametric prediction's less the other
    records' own noise, R/(R - 1) of it; at most 1."""
    if heldout.n_records >= 2 and np.isfinite(heldout.chi2_ceiling):
        return min(1.0, heldout.chi2_ceiling * (heldout.n_records - 1) / heldout.n_records)
    return 1.0


def systematic_scale(heldout: HeldOut) -> float:
    """The factor on a fit's 1-sigma for the systematic error held-out records show: the square root
    of the held-out chi2 over its noise floor, at least 1 (1 with nothing held out)."""
    if heldout.method == "in-sample" or not np.isfinite(heldout.chi2):
        return 1.0
    return float(np.sqrt(max(1.0, heldout.chi2 / noise_floor(heldout))))


def held_out(fit: Fit, *, band_hz=None, resolution_hz: float | None = None, readings: Sequence[Reading] = ()
             ) -> HeldOut:
    """The held-out figures of ``fit`` (module docstring), the attenuations over ``band_hz`` when
    given, at ``resolution_hz`` (default: a twentieth of the band), under ``readings`` (default:
    as fitted)."""
    from sysid.identification.uncertainty import jacobian

    rec = fit.bins.records
    if rec is None or rec.n_records < 2:
        return _in_sample(fit, band_hz, resolution_hz, readings)
    J, _ = jacobian(fit)
    lb, ub = bounds(fit.structure, fit.bins, fit.context)
    free = ~((fit.theta - lb <= 1e-6 * np.maximum(1.0, np.abs(lb)))
             | (ub - fit.theta <= 1e-6 * np.maximum(1.0, np.abs(ub))))
    predictions = fold_predictions(J[:, free], fit.bins.weight(fit.weights), fit.response(), rec)
    return prediction_scores(rec, fit.bins.f_hz, predictions, band_hz=band_hz, resolution_hz=resolution_hz,
                             readings=readings)


def prediction_scores(rec: RecordSpectra, f_hz, predictions: np.ndarray, *, band_hz=None,
                      resolution_hz: float | None = None, readings: Sequence[Reading] = ()) -> HeldOut:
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
    return out if band_hz is None else attenuations(out, rec, f, M, band_hz, resolution_hz, readings)


def attenuations(scores: HeldOut, rec: RecordSpectra, f: np.ndarray, M: np.ndarray, band_hz,
                 resolution_hz: float | None, readings: Sequence[Reading]) -> HeldOut:
    """``scores`` with the attenuation figures of the predictions ``M`` (R, n) over ``band_hz``
    (module docstring): each record's band-averaged H1 against its own prediction
    (:meth:`sysid.attenuation.Banded.held_out`)."""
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
    """M_-r at the bins for every record r: one Gauss-Newton step each (module docstring), the
    prediction to first order, M + (dM/dtheta) dtheta_r; ``J`` the weighted Jacobian (2n, P) of the
    parameters free to move (real rows then imaginary rows), ``w`` the weights, ``M`` the model."""
    G_all = rec.sxu.sum(axis=0) / rec.suu.sum(axis=0)
    others = (rec.sxu.sum(axis=0)[None, :] - rec.sxu) / (rec.suu.sum(axis=0)[None, :] - rec.suu)
    shift = (others - G_all[None, :]) * w[None, :]
    rhs = np.concatenate([shift.real, shift.imag], axis=1).T  # (2n, R)
    if J.shape[1] == 0:
        return np.tile(M, (rec.n_records, 1))
    # Columns scaled to unit norm, singular values below RCOND of the largest dropped: a direction
    # the response hardly depends on (a pole far above the band) is not moved by a record's noise.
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
    """The output noise power per group, sum_r |X_r - G U_r|^2 / (R - 1), smoothed over bins."""
    from sysid.identification.etfe import boxcar

    # a group of c bins and R records leaves R c - 1 complex degrees of freedom around its one estimate
    per_bin = _residual_power(rec, G_all[None, :]).sum(axis=0) / (rec.n_records * rec.counts - 1)
    h = (NOISE_SMOOTH_BINS - 1) // 2
    smoothed = boxcar(per_bin, np.full(per_bin.size, h)) * rec.counts
    # a noise-free (simulated) record: a floor of 1e-12 of the output's power keeps the ratios finite
    return np.maximum(smoothed, 1e-12 * np.mean(rec.sxx, axis=0) + 1e-300)


def _in_sample(fit: Fit, band_hz, resolution_hz: float | None, readings: Sequence[Reading]) -> HeldOut:
    """One record: the fit's own chi2 per bin and its attenuation of that record."""
    G, M, f = fit.bins.smoothed, fit.response(), fit.bins.f_hz
    resid = np.abs(fit.bins.response - M) ** 2
    rho = float(np.sqrt(np.sum(log_weights(f) * np.maximum(resid - fit.bins.sigma**2, 0.0)
                               / np.maximum(np.abs(M) ** 2, 1e-300)) / f.size))
    out = HeldOut("in-sample", 1, fit.chi2 / fit.bins.n, float("nan"), rho)
    rec = fit.bins.records
    if band_hz is None or rec is None:
        return out
    return attenuations(out, rec, f, M[None, :], band_hz, resolution_hz, readings)
