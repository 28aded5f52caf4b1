"""Fit of the full master model to an ETFE (paper Sec. 5, Fig. 7a), and what both fits share.

The reduced cancellation model (Fig. 7b, Eq. 7) is fitted in :mod:`sysid.identification.reduced_fit`;
both take their bins and weights from :mod:`sysid.identification.bins` and solve with
:mod:`sysid.identification.least_squares`.

Sampling convention. The log records position[k] = xm(kT) before force[k] acts and the force is
held over [kT, (k+1)T), so the ETFE of the device is the zero-order-hold discretisation of its
transfer function, Gf_zoh(e^{jwT}) (:func:`sysid.teleoperation.internal_loop.master_zoh_response`), not Gf(jw). Near
200 Hz at 5 kHz the two differ by about half a sample of delay (7 deg), as much phase as the
structural mode's damping gives it. The full fit therefore compares the *ZOH-sampled* response of
the continuous-time model with the ETFE (the parameters stay the continuous, physical ones); for
band-limited data (``FrequencyResponse.intersample == "bl"``, e.g. Silverbox) the continuous
response. Both fits use the unsmoothed trial mean ``raw_response``, so the boxcar does not widen
the lightly damped peak.

Full model (Fig. 7a): six parameters p = exp(theta), positive by construction, fitted by
weighted complex least squares (``scipy.optimize.least_squares``, real and imaginary parts)

    r_k = sqrt(w_k) (G_zoh(f_k; p) e^{-j w_k tau} - G_k) / sqrt(sigma_k^2 + (rho |G_k|)^2)

over the trustworthy band (sigma_k, rho and w_k: :mod:`sysid.identification.bins`). The start comes from features that cannot be mistaken: the high-frequency asymptote 1/(mm w^2),
the structural peak and the antiresonance of |G| w^2, and the low-frequency compliance 1/ku,
which fix mm, km, mh, ku through the exact relations of the 4th-order model

    wa^2 = (km + ku)/mh,   w1^2 w2^2 = km ku/(mm mh),   w1^2 + w2^2 = wa^2 + km/mm,

and a few damping ratios are tried from there (the best cost wins). When the data show no peak
with an antiresonance below it, the model is reported as not supported rather than fitted.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.bins import (
    MIN_FIT_BINS,
    NO_CONVERGENCE_HINT,
    NO_DATA_HINT,
    FitBins,
    fit_bins,
    relative_rms,
    trusted_bins,
)
from sysid.identification.least_squares import best_of_starts, standard_errors
from sysid.identification.peaks import PEAK_PROMINENCE, find_peaks
from sysid.identification.sampled_models import full_response, reduced_response
from sysid.models import FULL_PARAMETER_NAMES, FullModel, ReducedModel

__all__ = ["MAX_SUPPORTED_NRMSE", "MIN_ORDER_GAIN", "FullFit", "fit_full"]

# Relative rms misfit above which the full model is "not supported". Linear simulated devices give
# 0.01-0.05, friction and backlash 0.1-0.35 (the modes still right to 3 %); a wrong model order or
# a second unmodelled mode gives more.
MAX_SUPPORTED_NRMSE = 0.5


MIN_ORDER_GAIN = 3.0  # the two-mass model must cut the weighted squared error at least this much


MAX_DELAY_SAMPLES = 20  # fit_full(delay=True): the latency searched, 0 to this many sample periods


@dataclass(frozen=True)
class FullFit:
    """Result of :func:`fit_full`."""

    model: FullModel | None
    uncertainties: dict
    band_hz: tuple[float, float]
    nrmse: float
    supported: bool
    message: str
    delay_s: float = 0.0
    delay_uncertainty_s: float = 0.0
    resonances_hz: tuple = ()
    damping_ratios: tuple = ()
    antiresonance_hz: float = float("nan")

    def to_dict(self) -> dict | None:
        """MODEL.json's ``full`` section: None unless the fit is supported (readers would use it)."""
        if self.model is None or not self.supported:
            return None
        return {
            "parameters": self.model.parameters(),
            "uncertainties": self.uncertainties,
            "resonances_hz": list(self.resonances_hz),
            "damping_ratios": list(self.damping_ratios),
            "band_hz": list(self.band_hz),
            "delay_s": self.delay_s,
            "quality": {"nrmse": self.nrmse, "supported": bool(self.supported), "message": self.message},
        }

    def verdict_dict(self, *, with_rejected_fit: bool = True) -> dict:
        """MODEL.json's ``full_verdict``: supported or not and why, with a rejected fit for the record."""
        d: dict = {"supported": bool(self.supported), "message": self.message}
        if with_rejected_fit and self.model is not None and not self.supported:
            d["rejected_fit"] = {"parameters": self.model.parameters(), "resonances_hz": list(self.resonances_hz),
                                 "nrmse": self.nrmse}
        return d


@dataclass(frozen=True)
class _Features:
    """What the start values are computed from (:func:`_structural_features`)."""

    structural_hz: float
    antiresonance_hz: float
    motor_mass: float
    compliance: float


def fit_full(fr: FrequencyResponse, *, band=None, delay: bool = False) -> FullFit:
    """Fit the six physical parameters of the full model to ``fr`` (module docstring).

    Parameters
    ----------
    fr : FrequencyResponse
    band : (lo_hz, hi_hz), optional
        Fit band; default the trustworthy bins up to 0.45 of the sample rate.
    delay : bool
        Fit a pure delay tau >= 0 as well (measurement latency), up to 20 samples.

    Returns
    -------
    FullFit
        ``supported=False`` (and ``model=None`` when no fit was attempted) with the reason when the
        data do not show the model's two modes.

    Examples
    --------
    A noise-free log of the bundled testbed (modes at 3.0 and 72.0 Hz):

    >>> from sysid.identification.etfe import etfe
    >>> from sysid.identification.excitation import SweepDesign, swept_sine
    >>> from sysid.identification.full_fit import fit_full
    >>> from sysid.simulated_rig import simulate_master
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> exc = swept_sine(SweepDesign())  # the paper's 3 s sweep at 5 kHz
    >>> x = simulate_master(DEFAULT_TESTBED.ideal(), exc.force_n, exc.sample_rate_hz)
    >>> full = fit_full(etfe(exc.force_n, x, exc.sample_rate_hz))
    >>> full.supported, [round(f, 1) for f in full.resonances_hz]
    (True, [3.0, 72.0])
    """
    trusted = trusted_bins(fr)
    bins = fit_bins(fr, _default_band(fr, trusted) if band is None else band, trusted)
    features = _structural_features(bins)
    if features is None:
        lo, hi = bins.band_hz
        return FullFit(
            model=None, uncertainties={}, band_hz=bins.band_hz, nrmse=float("nan"), supported=False,
            message=(f"no structural resonance in {lo:.3g}-{hi:.3g} Hz: |G| w^2 shows no peak "
                     "with an antiresonance below it, so the data do not support the two-mass model"),
        )
    return _judged(bins, features, _fitted(bins, features, delay), delay)


def _default_band(fr: FrequencyResponse, trusted: np.ndarray) -> tuple[float, float]:
    f_ok = fr.f_hz[trusted]
    if f_ok.size < MIN_FIT_BINS:
        raise FitError(f"only {f_ok.size} trustworthy bins in the ETFE (at least {MIN_FIT_BINS} needed); "
                       f"{NO_DATA_HINT}")
    return float(f_ok[0]), float(min(f_ok[-1], 0.45 * fr.sample_rate_hz))


def _structural_features(bins: FitBins) -> _Features | None:
    """Structural peak, antiresonance below it, high-frequency mass, low-frequency compliance; None
    without a peak that has an antiresonance below it."""
    f = bins.f_hz
    H = np.abs(bins.smoothed) * (2 * np.pi * f) ** 2  # -> 1/mm above the modes
    # Resample log H on a log-frequency grid (60 per decade) so peak tests do not depend on df.
    grid = np.geomspace(f[0], f[-1], max(int(60 * np.log10(f[-1] / f[0])), 8))
    logH = np.interp(np.log(grid), np.log(f), np.log(np.maximum(H, 1e-300)))
    peaks, props = find_peaks(logH, prominence=PEAK_PROMINENCE)
    dips, _ = find_peaks(-logH, prominence=0.05)
    small, _ = find_peaks(logH, prominence=0.1)  # lesser humps, e.g. a heavily damped hand mode
    best = None
    for p, _ in sorted(zip(peaks, props["prominences"], strict=True), key=lambda t: -t[1]):
        # The antiresonance: the deepest dip between the next hump below this peak and the peak.
        below = small[small < p]
        lo = int(below[-1]) if below.size else 0
        cand = dips[(dips > lo) & (dips < p)]
        if cand.size == 0:
            continue  # no antiresonance inside the band below this peak
        a = int(cand[np.argmin(logH[cand])])
        if logH[p] - logH[a] < PEAK_PROMINENCE:
            continue
        best = (grid[p], grid[a])
        break
    if best is None:
        return None
    top = f >= max(2.0 * best[0], f[-1] / 1.5)
    if top.sum() < 3:
        top = f >= np.quantile(f, 0.8)
    low = f <= f[0] * 1.5
    return _Features(structural_hz=float(best[0]), antiresonance_hz=float(best[1]),
                     motor_mass=float(np.median(1.0 / H[top])),
                     compliance=float(np.median(np.abs(bins.smoothed[low]))))


def _full_from_features(mm, f_struct, f_anti, compliance, zeta_s, zeta_h) -> np.ndarray:
    w2, wa = 2 * np.pi * f_struct, 2 * np.pi * f_anti
    ku = 1.0 / compliance
    w1sq = 0.0
    for _ in range(50):
        km = mm * max(w1sq + w2**2 - wa**2, 0.05 * w2**2)
        mh = (km + ku) / wa**2
        w1sq = km * ku / (mm * mh * w2**2)
    mu = mm * mh / (mm + mh)
    bm = 2 * zeta_s * np.sqrt(km * mu)
    bu = 2 * zeta_h * np.sqrt(ku * (mm + mh))
    return np.array([mm, mh, km, bm, ku, bu])


def _fitted(bins: FitBins, features: _Features, delay: bool):
    """The weighted complex least squares of the module docstring from four damping starts."""
    f, G, fs = bins.f_hz, bins.response, bins.fs_hz
    sw = np.sqrt(bins.log_weight) / bins.sigma

    def resid(theta):
        tau = theta[6] if delay else 0.0
        r = (full_response(FullModel.from_vector(np.exp(theta[:6])), f, fs, tau, intersample=bins.intersample) - G) * sw
        return np.concatenate([r.real, r.imag])

    lb, ub = np.full(6, -np.inf), np.full(6, np.inf)
    if delay:
        lb, ub = np.append(lb, 0.0), np.append(ub, MAX_DELAY_SAMPLES / fs)
    starts = []
    for zs in (0.02, 0.1):
        for zh in (0.2, 0.6):
            theta0 = np.log(_full_from_features(features.motor_mass, features.structural_hz,
                                                features.antiresonance_hz, features.compliance, zs, zh))
            starts.append(np.append(theta0, 0.0) if delay else theta0)
    best = best_of_starts(resid, starts, bounds=(lb, ub), max_nfev=400, xtol=1e-10, ftol=1e-10)
    if best is None or not np.isfinite(best.cost):
        raise FitError(f"the full-model fit did not converge from any starting point; {NO_CONVERGENCE_HINT}")
    return best


def _judged(bins: FitBins, features: _Features, sol, delay: bool) -> FullFit:
    """The fitted model with its uncertainties, and whether the data support it (:func:`_doubts`)."""
    model = FullModel.from_vector(np.exp(sol.x[:6]))
    tau = float(sol.x[6]) if delay else 0.0
    Gm = full_response(model, bins.f_hz, bins.fs_hz, tau, intersample=bins.intersample)
    sd = standard_errors(sol.jac, sol.fun)
    params = model.vector()
    modes = model.modes()
    fit = FullFit(
        model=model, uncertainties={n: float(params[i] * sd[i]) for i, n in enumerate(FULL_PARAMETER_NAMES)},
        band_hz=bins.band_hz, nrmse=relative_rms(Gm, bins.response, bins.magnitude, bins.log_weight),
        supported=True, message="fit supported by the data", delay_s=tau,
        delay_uncertainty_s=float(sd[6]) if delay else 0.0, resonances_hz=tuple(m.frequency_hz for m in modes),
        damping_ratios=tuple(m.damping_ratio for m in modes), antiresonance_hz=features.antiresonance_hz,
    )
    doubts = _doubts(fit, bins, features, sol.cost)
    return replace(fit, supported=False, message="; ".join(doubts)) if doubts else fit


def _doubts(fit: FullFit, bins: FitBins, features: _Features, cost: float) -> list[str]:
    """Why the data do not support the fitted two-mass model (empty when they do)."""
    assert fit.model is not None
    lo, hi = fit.band_hz
    res_hz = fit.resonances_hz
    messages = []
    if len(res_hz) < 2:
        messages.append("the fitted model has fewer than two resonant modes")
    elif not (lo <= res_hz[-1] <= hi):
        messages.append(f"the fitted structural resonance {res_hz[-1]:.4g} Hz lies outside the band")
    if fit.nrmse > MAX_SUPPORTED_NRMSE:
        messages.append(f"normalised error {fit.nrmse:.2f} exceeds {MAX_SUPPORTED_NRMSE}")
    params = fit.model.vector()
    rel = np.array([fit.uncertainties[n] / params[i] for i, n in enumerate(FULL_PARAMETER_NAMES)])
    if not np.all(np.isfinite(rel)) or rel[[0, 1, 2, 4]].max() > 0.5:
        messages.append("masses or stiffnesses are undetermined (relative uncertainty above 50 %)")
    # Model order: a single mass-spring-damper fitted over the same bins with the same weights must
    # explain clearly less (weighted squared error at least MIN_ORDER_GAIN times larger); else the
    # second mode is not in the data (e.g. a one-mode device whose low-frequency noise the extra
    # mode absorbs).
    single_cost = _single_mode_cost(bins, features)
    if single_cost < MIN_ORDER_GAIN * cost:
        messages.append(
            f"a single mass-spring-damper explains the data almost as well (weighted error "
            f"{single_cost / max(cost, 1e-300):.2f}x the two-mass model's, below {MIN_ORDER_GAIN:g}x)"
        )
    return messages


def _single_mode_cost(bins: FitBins, features: _Features) -> float:
    """Least-squares cost of the best 1/(m s^2 + b s + k) under the full fit's weights."""
    f, G, fs = bins.f_hz, bins.response, bins.fs_hz
    sw = np.sqrt(bins.log_weight) / bins.sigma

    def resid(theta):
        r = (reduced_response(ReducedModel(*np.exp(theta)), f, fs, intersample=bins.intersample) - G) * sw
        return np.concatenate([r.real, r.imag])

    m0 = features.motor_mass
    k0 = m0 * (2 * np.pi * features.structural_hz) ** 2
    starts = []
    for scale in (1.0, 3.0):  # the motor mass alone, or more of the mass moving
        for zeta in (0.03, 0.3):
            m = m0 * scale
            starts.append(np.log([m, 2 * zeta * np.sqrt(k0 * scale * m), k0 * scale]))
    best = best_of_starts(resid, starts, max_nfev=200)
    return np.inf if best is None else float(best.cost)
