"""Fit of the full master model to an ETFE (paper Sec. 5, Fig. 7a), and what both fits share.

The reduced cancellation model (Fig. 7b, Eq. 7) is fitted in :mod:`sysid.identification.reduced_fit`, which uses
the band checks, bin selection, weights and the full model's response defined here.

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

over the trustworthy band: sigma_k the ETFE's standard error, rho = 2 % a floor for model error
(relative to the smoothed magnitude, so that a bin made small by noise gains no weight),
w_k = (f_{k+1} - f_{k-1}) / (2 f_k) so that every decade weighs the same however many bins it has.
The start comes from features that cannot be mistaken: the high-frequency asymptote 1/(mm w^2),
the structural peak and the antiresonance of |G| w^2, and the low-frequency compliance 1/ku,
which fix mm, km, mh, ku through the exact relations of the 4th-order model

    wa^2 = (km + ku)/mh,   w1^2 w2^2 = km ku/(mm mh),   w1^2 + w2^2 = wa^2 + km/mm,

and a few damping ratios are tried from there (the best cost wins). When the data show no peak
with an antiresonance below it, the model is reported as not supported rather than fitted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.checks import check_band
from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.bins import (
    MIN_FIT_BINS,
    MODEL_ERROR_FLOOR,
    NO_CONVERGENCE_HINT,
    NO_DATA_HINT,
    log_weights,
    relative_rms,
    select_bins,
    trusted_bins,
)
from sysid.identification.peaks import PEAK_PROMINENCE, find_peaks
from sysid.identification.sampled_models import full_response, reduced_response
from sysid.models import FULL_PARAMETER_NAMES, FullModel, ReducedModel

# Relative rms misfit above which the full model is "not supported". Linear simulated devices give
# 0.01-0.05, friction and backlash 0.1-0.35 (the modes still right to 3 %); a wrong model order or
# a second unmodelled mode gives more.
MAX_SUPPORTED_NRMSE = 0.5


MIN_ORDER_GAIN = 3.0  # the two-mass model must cut the weighted squared error at least this much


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


def _features(fr: FrequencyResponse, sel: np.ndarray):
    """Structural peak, antiresonance below it, high-frequency mass, low-frequency compliance."""
    f = fr.f_hz[sel]
    H = np.abs(fr.response[sel]) * (2 * np.pi * f) ** 2  # -> 1/mm above the modes
    # Resample log H on a log-frequency grid (60 per decade) so peak tests do not depend on df.
    grid = np.geomspace(f[0], f[-1], max(int(60 * np.log10(f[-1] / f[0])), 8))
    logH = np.interp(np.log(grid), np.log(f), np.log(np.maximum(H, 1e-300)))
    peaks, props = find_peaks(logH, prominence=PEAK_PROMINENCE)
    dips, _ = find_peaks(-logH, prominence=0.05)
    small, _ = find_peaks(logH, prominence=0.1)  # lesser humps, e.g. a heavily damped hand mode
    best = None
    for p, prom in sorted(zip(peaks, props["prominences"]), key=lambda t: -t[1]):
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
    top = f >= f[-1] / 1.5 if best is None else f >= max(2.0 * best[0], f[-1] / 1.5)
    if top.sum() < 3:
        top = f >= np.quantile(f, 0.8)
    mm = float(np.median(1.0 / H[top]))
    low = f <= f[0] * 1.5
    compliance = float(np.median(np.abs(fr.response[sel][low])))
    return best, mm, compliance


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


def _single_mode_cost(f, G, sw, fs, intersample, m0, f_res) -> float:
    """Least-squares cost of the best 1/(m s^2 + b s + k) under the full fit's weights."""
    from scipy.optimize import least_squares

    def resid(theta):
        r = (reduced_response(ReducedModel(*np.exp(theta)), f, fs, intersample=intersample) - G) * sw
        return np.concatenate([r.real, r.imag])

    best = np.inf
    k0 = m0 * (2 * np.pi * f_res) ** 2
    for scale in (1.0, 3.0):  # the motor mass alone, or more of the mass moving
        for zeta in (0.03, 0.3):
            m = m0 * scale
            theta0 = np.log([m, 2 * zeta * np.sqrt(k0 * scale * m), k0 * scale])
            try:
                best = min(best, least_squares(resid, theta0, x_scale="jac", max_nfev=200).cost)
            except (ValueError, np.linalg.LinAlgError):
                continue
    return float(best)


def _damping_ratios(model: FullModel) -> tuple[tuple, tuple]:
    modes = model.modes()
    return tuple(m.frequency_hz for m in modes), tuple(m.damping_ratio for m in modes)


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
    """
    from scipy.optimize import least_squares

    fs = fr.sample_rate_hz
    trusted = trusted_bins(fr)
    if band is None:
        f_ok = fr.f_hz[trusted]
        if f_ok.size < MIN_FIT_BINS:
            raise FitError(f"only {f_ok.size} trustworthy bins in the ETFE (at least {MIN_FIT_BINS} needed); "
                       f"{NO_DATA_HINT}")
        band = (float(f_ok[0]), float(min(f_ok[-1], 0.45 * fs)))
    band = check_band(band, fr.sample_rate_hz)
    sel = select_bins(fr, band, trusted)
    f = fr.f_hz[sel]
    G = fr.raw_response[sel]
    sigma = np.sqrt(fr.uncertainty[sel] ** 2 + (MODEL_ERROR_FLOOR * fr.magnitude[sel]) ** 2)
    sw = np.sqrt(log_weights(f)) / sigma

    feat, mm0, compliance = _features(fr, sel)
    if feat is None:
        return FullFit(
            model=None, uncertainties={}, band_hz=band, nrmse=float("nan"), supported=False,
            message=(
                f"no structural resonance in {band[0]:.3g}-{band[1]:.3g} Hz: |G| w^2 shows no peak "
                "with an antiresonance below it, so the data do not support the two-mass model"
            ),
        )
    f_struct, f_anti = feat

    def model_of(theta):
        return FullModel.from_vector(np.exp(theta[:6]))

    def resid(theta):
        tau = theta[6] if delay else 0.0
        r = (full_response(model_of(theta), f, fs, tau, intersample=fr.intersample) - G) * sw
        return np.concatenate([r.real, r.imag])

    best = None
    for zs in (0.02, 0.1):
        for zh in (0.2, 0.6):
            p0 = _full_from_features(mm0, f_struct, f_anti, compliance, zs, zh)
            theta0 = np.log(p0)
            lb, ub = np.full(6, -np.inf), np.full(6, np.inf)
            if delay:
                theta0 = np.append(theta0, 0.0)
                lb, ub = np.append(lb, 0.0), np.append(ub, 20.0 / fs)
            try:
                sol = least_squares(resid, theta0, bounds=(lb, ub), x_scale="jac", max_nfev=400,
                                    xtol=1e-10, ftol=1e-10)
            except (ValueError, np.linalg.LinAlgError):
                continue
            if best is None or sol.cost < best.cost:
                best = sol
    if best is None or not np.isfinite(best.cost):
        raise FitError(f"the full-model fit did not converge from any starting point; {NO_CONVERGENCE_HINT}")
    theta = best.x
    model = model_of(theta)
    tau = float(theta[6]) if delay else 0.0
    Gm = full_response(model, f, fs, tau, intersample=fr.intersample)
    w = log_weights(f)
    nrmse = relative_rms(Gm, G, fr.magnitude[sel], w)
    # 1-sigma from the Jacobian, scaled by the residual variance (the weights are relative).
    J = best.jac
    dof = max(J.shape[0] - J.shape[1], 1)
    s2 = 2 * best.cost / dof
    try:
        cov = np.linalg.pinv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        cov = np.full((J.shape[1], J.shape[1]), np.inf)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    params = model.vector()
    unc = {n: float(params[i] * sd[i]) for i, n in enumerate(FULL_PARAMETER_NAMES)}
    res_hz, zetas = _damping_ratios(model)
    messages = []
    if len(res_hz) < 2:
        messages.append("the fitted model has fewer than two resonant modes")
    elif not (band[0] <= res_hz[-1] <= band[1]):
        messages.append(f"the fitted structural resonance {res_hz[-1]:.4g} Hz lies outside the band")
    if nrmse > MAX_SUPPORTED_NRMSE:
        messages.append(f"normalised error {nrmse:.2f} exceeds {MAX_SUPPORTED_NRMSE}")
    rel = np.array([unc[n] / params[i] for i, n in enumerate(FULL_PARAMETER_NAMES)])
    if not np.all(np.isfinite(rel)) or rel[[0, 1, 2, 4]].max() > 0.5:
        messages.append("masses or stiffnesses are undetermined (relative uncertainty above 50 %)")
    # Model order: a single mass-spring-damper fitted over the same bins with the same weights must
    # explain clearly less (weighted squared error at least MIN_ORDER_GAIN times larger); else the
    # second mode is not in the data (e.g. a one-mode device whose low-frequency noise the extra
    # mode absorbs).
    single_cost = _single_mode_cost(f, G, sw, fs, fr.intersample, mm0, f_struct)
    if single_cost < MIN_ORDER_GAIN * best.cost:
        messages.append(
            f"a single mass-spring-damper explains the data almost as well (weighted error "
            f"{single_cost / max(best.cost, 1e-300):.2f}x the two-mass model's, below {MIN_ORDER_GAIN:g}x)"
        )
    supported = not messages
    message = "fit supported by the data" if supported else "; ".join(messages)
    return FullFit(
        model=model, uncertainties=unc, band_hz=band, nrmse=nrmse, supported=supported,
        message=message, delay_s=tau, delay_uncertainty_s=float(sd[6]) if delay else 0.0,
        resonances_hz=res_hz, damping_ratios=zetas, antiresonance_hz=float(f_anti),
    )

