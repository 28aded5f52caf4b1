"""Fit of the reduced (cancellation) master model to an ETFE (paper Sec. 5, Fig. 7b, Eq. 6-7).

Reduced model (Fig. 7b, Eq. 7): Ghat = 1/(m s^2 + b s + k), a cancellation filter, compared in
the form it runs in. For device logs that is its Tustin discretisation at the log's rate,
s = 2 fs (z - 1)/(z + 1) (:func:`sysid.identification.sampled_models.cancellation_response`, the
response of the filter export writes), so the ZOH half-sample delay of the device (:mod:`sysid.identification.full_fit`) shows as a residual
the fit trades off instead of a phase error that export would add afterwards; for band-limited
data it is the continuous model. The parameters are theta = log(m, f_r, zeta), with
k = m (2 pi f_r)^2 and b = 2 zeta sqrt(k m): positive by construction, the resonance explicit.

With a supported full model (:func:`fit_reduced`): default band 0.8 to 3 times the structural
resonance (:func:`default_reduced_band`), weighted least squares emphasising the bins at the mode,
subject to Eq. 6 keeping its sign on the band (SLSQP),

    min  sum_k w_k |Ghat_T(f_k) - G_k|^2 / (sigma_k^2 + (rho |G_k|)^2)
    s.t. Re(Ghat_T(f_j) / Gf(f_j)) <= 1 - SIGN_MARGIN   for every f_j in the band,

with G_k the unsmoothed ETFE, sigma_k, rho and the log-frequency weights those of the full fit
(:mod:`sysid.identification.full_fit`), the weights raised by a Gaussian in log frequency at the structural mode.

The sign rule. With the cancellation the internal loop is L1 ~ (Gf - Ghat) z^-d Gs (Eq. 6); it
keeps the sign of the uncancelled loop where Re((Gf - Ghat)/Gf) = 1 - Re(Ghat/Gf) > 0. The
reference Gf is the supported full model's response (:func:`sysid.identification.sampled_models.full_response`), smooth and
noise-free, not the ETFE; SIGN_MARGIN = 10 % covers the full model's own error and the nonlinear
device's departure from it. On data/paper-testbed.h5 that gives an attenuation of 4.4-4.5 at the
mode and a contact-loop lambda_max of 29 (a bound |Gf - Ghat| <= 0.95|Gf| instead gives 25 and
lets Eq. 6 change sign at 52-67 and 74-77 Hz).

Without a supported full model (Silverbox, EMPS): least squares with |Gf - Ghat| <= 0.95|Gf|
against the ETFE (:func:`_fit_without_full_model`), no sign rule.
``teleid fit --loop`` starts from this fit and tunes the model to a contact loop instead
(:func:`sysid.cancellation.loop_tuning.tune_reduced_for_loop`, which also returns a :class:`ReducedFit`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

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
from sysid.identification.full_fit import FullFit
from sysid.identification.least_squares import (
    best_of_starts,
    central_jacobian,
    standard_errors,
)
from sysid.identification.peaks import PEAK_PROMINENCE, find_peaks
from sysid.identification.sampled_models import (
    cancellation_response,
    full_response,
)
from sysid.models import REDUCED_PARAMETER_NAMES, ReducedModel
from sysid.sampled import tustin_s

__all__ = [
    "BAND_HIGH_FACTOR",
    "BAND_LOW_FACTOR",
    "MODE_EMPHASIS",
    "MODE_WIDTH",
    "NO_FULL_MODEL_MARGIN",
    "PENALTY_WEIGHT",
    "SIGN_MARGIN",
    "ReducedFit",
    "default_reduced_band",
    "fit_reduced",
]

# Reduced model: Re(Ghat/Gf) <= 1 - SIGN_MARGIN on its band (Eq. 6 keeps its sign). Measured on the
# fixtures (verify's data-based check, smoothed ETFE): 0.05 leaves sign changes in the data of
# data/backlash.h5 at 58, 60 and 71-73 Hz (friction and backlash move the measured response off
# the linear full model by more than 5 % near the mode); 0.1 leaves none on either fixture, for
# an attenuation at the mode of 4.5 instead of 5.4 on data/paper-testbed.h5 (lambda_max 29
# instead of 27); 0.15 gives 3.9.
SIGN_MARGIN = 0.1


NO_FULL_MODEL_MARGIN = 0.05  # without a full model: |Gf - Ghat| <= (1 - margin)|Gf| vs the ETFE


BAND_LOW_FACTOR = 0.8  # default reduced band: 0.8 f_res ...


BAND_HIGH_FACTOR = 3.0  # ... to 3 f_res (default_reduced_band)


MODE_EMPHASIS = 10.0  # extra weight at the structural mode in the reduced fit ...


MODE_WIDTH = 0.05  # ... over a Gaussian of this relative width in log frequency


PENALTY_WEIGHT = 30.0  # no full model: per unit of violation of |Gf - Ghat| <= (1 - margin)|Gf|


@dataclass(frozen=True)
class ReducedFit:
    """Result of :func:`fit_reduced` (and of :func:`sysid.cancellation.loop_tuning.tune_reduced_for_loop`)."""

    model: ReducedModel
    uncertainties: dict
    band_hz: tuple[float, float]
    nrmse: float
    max_overestimate: float  # max over the band of |Gf - Ghat| / |Gf|
    max_re_ratio: float = float("nan")  # max over the band of Re(Ghat/Gf) (Eq. 6 keeps its sign below 1)
    sign_margin: float = SIGN_MARGIN
    tuned_for_loop: dict | None = None
    notes: tuple = field(default_factory=tuple)

    def to_dict(self) -> dict:
        """MODEL.json's ``reduced`` section."""
        return {
            "parameters": self.model.parameters(),
            "uncertainties": self.uncertainties,
            "resonance_hz": self.model.resonance_hz,
            "damping_ratio": self.model.damping_ratio,
            "band_hz": list(self.band_hz),
            "quality": {"nrmse": self.nrmse, "max_overestimate": self.max_overestimate,
                        # Eq. 6 keeps its sign on the band where Re(Ghat/Gf) < 1
                        "max_re_ratio": self.max_re_ratio, "sign_limit": 1.0 - self.sign_margin,
                        "notes": list(self.notes)},
            "tuned_for_loop": self.tuned_for_loop,
        }


def default_reduced_band(full: FullFit | None, fr: FrequencyResponse) -> tuple[float, float]:
    """The band the reduced model must match, around the structural mode (Sec. 4 of the paper).

    * Full model supported: BAND_LOW_FACTOR (0.8) x f_res to 3 f_res, clipped to the trustworthy
      data (f_res the fitted structural resonance). The band carries the no-sign-change rule
      (:func:`fit_reduced`), so its lower edge is a design choice: between the antiresonance and
      the mode Gf rises from ~0 through the spring line, and a 1/(m s^2 + b s + k), which has no
      zero, lies above it there; keeping Re(Ghat/Gf) <= 1 down to the antiresonance's side forces
      a stiffer, heavier model away from the mode. Measured on the default testbed (true Gf):
      band from 0.8 f_res (58 Hz) gives attenuation 5.5 at the mode and a contact-loop lambda_max
      of 32; from 52 Hz (the geometric mean of antiresonance and resonance) 3.6 and 20. Below
      0.8 f_res the internal loop is set by the hand's mode, where Ghat is deliberately small.
    * Otherwise, if |G| w^2 has a resonance peak at least a decade above the lowest trustworthy
      bin (a single-mode device such as the Silverbox): f_peak/2 to 3 f_peak.
    * Otherwise (no resonance, e.g. EMPS): the top decade of the trustworthy data, where the
      crossover lies; the model is meant to be small below it anyway.
    """
    trusted = trusted_bins(fr)
    f_ok = fr.f_hz[trusted]
    if f_ok.size < MIN_FIT_BINS:
        raise FitError(f"only {f_ok.size} trustworthy bins in the ETFE (at least {MIN_FIT_BINS} needed); "
                       f"{NO_DATA_HINT}")
    top = float(min(f_ok[-1], 0.45 * fr.sample_rate_hz))
    bottom = float(f_ok[0])
    if full is not None and full.supported and len(full.resonances_hz) >= 2:
        f_res = full.resonances_hz[-1]
        lo = float(max(BAND_LOW_FACTOR * f_res, bottom))
        hi = float(min(BAND_HIGH_FACTOR * f_res, top))
        if hi > lo:
            return lo, hi
    H = np.abs(fr.response[trusted]) * (2 * np.pi * f_ok) ** 2
    grid = np.geomspace(f_ok[0], f_ok[-1], max(int(60 * np.log10(f_ok[-1] / f_ok[0])), 8))
    logH = np.interp(np.log(grid), np.log(f_ok), np.log(np.maximum(H, 1e-300)))
    peaks, props = find_peaks(logH, prominence=PEAK_PROMINENCE)
    # A resonance within a decade of the lowest trustworthy bin is not told apart from drift and
    # closed-loop effects (EMPS shows such a bump at 1 Hz from its position controller).
    keep = grid[peaks] >= 10 * bottom
    peaks, prominences = peaks[keep], props["prominences"][keep]
    if peaks.size:
        f_peak = float(grid[peaks[int(np.argmax(prominences))]])
        lo, hi = max(f_peak / 2, bottom), min(3 * f_peak, top)
        if hi > lo:
            return float(lo), float(hi)
    return float(max(top / 10, bottom)), top


def _reduced_from_theta(theta) -> ReducedModel:
    """theta = log(m, f_r, zeta) -> (m, b, k): positive by construction, resonance explicit."""
    return ReducedModel.from_resonance(*np.exp(theta))


def fit_reduced(fr: FrequencyResponse, *, band=None, full: FullFit | None = None,
                margin: float | None = None) -> ReducedFit:
    """Fit Ghat = 1/(m s^2 + b s + k) to ``fr`` over ``band``, accurate at the structural mode and
    never reversing the cancelled loop gain (Eq. 6) on the band.

    Parameters
    ----------
    fr : FrequencyResponse
    band : (lo_hz, hi_hz), optional
        Default :func:`default_reduced_band` (0.8 to 3 times the structural resonance).
    full : FullFit, optional
        The full fit; when supported it is the reference Gf of the sign constraint. Without a
        supported one, :func:`_fit_without_full_model` (no sign rule: see there).
    margin : float, optional
        The constraint is Re(Ghat/Gf) <= 1 - margin on the band; default SIGN_MARGIN (0.1), and
        NO_FULL_MODEL_MARGIN (0.05) for the |Gf - Ghat| bound without a full model.

    Returns
    -------
    ReducedFit

    Notes
    -----
    With theta = log(m, f_r, zeta) (k = m (2 pi f_r)^2, b = 2 zeta sqrt(k m)), solve (SLSQP)

        min  sum_k w_k |Ghat_T(f_k) - G_k|^2 / (sigma_k^2 + (rho |G_k|)^2)
        s.t. Re(Ghat_T(f_j) / Gf(f_j)) <= 1 - margin   for every f_j in the band,

    Ghat_T the Tustin filter at the log's rate (:func:`sysid.sampled.tustin_s`; the continuous
    model for band-limited data), G_k the unsmoothed ETFE, w_k the log-frequency weights times
    1 + MODE_EMPHASIS exp(-(ln(f/f_res))^2 / (2 MODE_WIDTH^2)): the bins within a few per cent
    of the structural mode dominate, since that is where Eq. 6 needs the cancellation (the
    attenuation |Gf|/|Gf - Ghat| there is what the fit maximises in effect, 1/A^2 being the
    relative squared error).

    The constraint is Eq. 6's sign: L1 ~ (Gf - Ghat) z^-d Gs keeps the sign of the uncancelled
    loop where Re((Gf - Ghat)/Gf) = 1 - Re(Ghat/Gf) > 0; ``teleid verify`` warns where it fails.
    Its reference Gf is the supported full model's ZOH response, not the ETFE: smooth and
    noise-free, so the constraint does not chase noise (the margin of 10 % covers the full model's
    own error, <= 0.2 % in its parameters on the fixture, and the nonlinear device's departure
    from it: see SIGN_MARGIN). It is evaluated on the fit's bins plus
    a 200-point log grid over the band, so gaps in the trustworthy data leave it checked.

    Examples
    --------
    A noise-free log of the bundled testbed (structural mode 72.0 Hz): the model is fitted over
    0.8-3 times the mode and keeps Re(Ghat/Gf) at the limit 0.9 there.

    >>> from sysid.identification.etfe import etfe
    >>> from sysid.identification.excitation import SweepDesign, swept_sine
    >>> from sysid.identification.full_fit import fit_full
    >>> from sysid.identification.reduced_fit import fit_reduced
    >>> from sysid.simulated_rig import simulate_master
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> exc = swept_sine(SweepDesign())
    >>> x = simulate_master(DEFAULT_TESTBED.ideal(), exc.force_n, exc.sample_rate_hz)
    >>> fr = etfe(exc.force_n, x, exc.sample_rate_hz)
    >>> red = fit_reduced(fr, full=fit_full(fr))
    >>> [round(f) for f in red.band_hz], round(red.model.resonance_hz, 1), round(red.max_re_ratio, 3)
    ([58, 207], 72.6, 0.9)
    """
    if band is None:
        band = default_reduced_band(full, fr)
    bins = fit_bins(fr, band)
    if full is None or not full.supported or full.model is None:
        return _fit_without_full_model(bins, NO_FULL_MODEL_MARGIN if margin is None else float(margin),
                                       periodic=fr.leakage == "periodic")
    return _fit_sign_safe(bins, full, SIGN_MARGIN if margin is None else float(margin))


def _fit_sign_safe(bins: FitBins, full: FullFit, margin: float) -> ReducedFit:
    """The constrained fit of :func:`fit_reduced`'s Notes, reference Gf the full model."""
    from scipy.optimize import minimize

    assert full.model is not None
    f, G, fs, band = bins.f_hz, bins.response, bins.fs_hz, bins.band_hz
    fc = np.union1d(f, np.geomspace(band[0], band[1], 200))
    ref = full_response(full.model, fc, fs, full.delay_s, intersample=bins.intersample)

    H = np.abs(G) * (2 * np.pi * f) ** 2
    top = f >= np.quantile(f, 0.8)
    m0 = float(np.median(1.0 / H[top]))
    f_res = full.resonances_hz[-1]
    emphasis = 1.0 + MODE_EMPHASIS * np.exp(-0.5 * (np.log(f / f_res) / MODE_WIDTH) ** 2)
    sw = np.sqrt(bins.log_weight * emphasis) / bins.sigma
    scale = float(np.sum(np.abs(G * sw) ** 2))

    at_f, at_fc = _compared_at(bins, f), _compared_at(bins, fc)

    def objective(theta):
        r = (at_f(_reduced_from_theta(theta)) - G) * sw
        return float(np.sum(r.real**2 + r.imag**2)) / scale

    def slack(theta):
        return (1.0 - margin) - np.real(at_fc(_reduced_from_theta(theta)) / ref)

    f_top = min(band[1], 0.45 * fs)
    bounds = [(np.log(m0 / 10), np.log(m0 * 100)), (np.log(band[0] / 10), np.log(f_top)), (np.log(1e-3), 0.0)]
    f_start = float(np.clip(f_res, np.exp(bounds[1][0]) * 1.01, f_top * 0.99))
    best = None
    with np.errstate(all="ignore"):
        # Three masses (the high-frequency asymptote's, and heavier: the sign rule wants Ghat below
        # Gf above the mode) at the mode; on the fixtures all nine of (x1, x1.75, x3) x zeta (0.02,
        # 0.1, 0.4) reached the same optimum, zeta 0.02 in the fewest iterations.
        for mscale in (1.0, 1.0 / 0.57, 3.0):
            theta0 = np.log([m0 * mscale, f_start, 0.02])
            try:
                sol = minimize(objective, theta0, method="SLSQP", bounds=bounds,
                               constraints=[{"type": "ineq", "fun": slack}],
                               options={"maxiter": 200, "ftol": 1e-10})
            except (ValueError, np.linalg.LinAlgError):
                continue
            if not np.all(np.isfinite(sol.x)) or not np.isfinite(sol.fun):
                continue
            feasible = float(np.min(slack(sol.x))) >= -1e-6
            key = (not feasible, sol.fun if feasible else -float(np.min(slack(sol.x))))
            if best is None or key < best[0]:
                best = (key, sol)
    if best is None:
        raise FitError(f"the reduced-model fit did not converge from any starting point; {NO_CONVERGENCE_HINT}")
    feasible = not best[0][0]
    model = _reduced_from_theta(best[1].x)
    nrmse = relative_rms(at_f(model), G, bins.magnitude, bins.log_weight)
    ratio = at_fc(model) / ref
    max_re = float(np.max(ratio.real))
    notes: tuple[str, ...] = ()
    if not feasible:
        notes = (f"no 1/(m s^2 + b s + k) keeps Re(Ghat/Gf) <= {1 - margin:g} on the band "
                 f"(closest: {max_re:.3f}); Eq. 6 changes sign somewhere on it",)
    return ReducedFit(model=model, uncertainties=_uncertainties(model, bins), band_hz=band, nrmse=nrmse,
                      max_overestimate=float(np.max(np.abs(1.0 - ratio))), max_re_ratio=max_re,
                      sign_margin=margin, notes=notes)


def _uncertainties(model: ReducedModel, bins: FitBins) -> dict[str, float]:
    """1-sigma errors of (m, b, k) from the Jacobian of the unemphasised, unconstrained residuals in
    log parameters (:func:`sysid.identification.least_squares.standard_errors`)."""
    sw0 = np.sqrt(bins.log_weight) / bins.sigma
    p = np.array([model.mass, model.damping, model.stiffness])
    at_f = _compared_at(bins, bins.f_hz)

    def resid(logp):
        r = (at_f(ReducedModel(*np.exp(logp))) - bins.response) * sw0
        return np.concatenate([r.real, r.imag])

    sd = standard_errors(central_jacobian(resid, np.log(p)), resid(np.log(p)))
    return {n: float(p[i] * sd[i]) for i, n in enumerate(REDUCED_PARAMETER_NAMES)}


def _compared_at(bins: FitBins, f_hz) -> Callable[[ReducedModel], np.ndarray]:
    """Ghat at ``f_hz`` as the fit compares it, for any candidate: the Tustin filter at the log's
    rate, the model at the warped points :func:`sysid.sampled.tustin_s` (computed once here), or the
    continuous model for band-limited data."""
    if bins.intersample != "zoh":
        return lambda model: model.response(f_hz)
    s = tustin_s(f_hz, bins.fs_hz)
    return lambda model: model.at(s)


def _fit_without_full_model(bins: FitBins, margin: float, *, periodic: bool) -> ReducedFit:
    """The reduced fit without a supported full model (Silverbox, EMPS): least squares with a soft
    penalty keeping |Gf - Ghat| <= (1 - margin)|Gf| against the ETFE (raw for averaged periods,
    smoothed otherwise). Eq. 6's sign rule is not imposed: its only reference would be the
    noisy ETFE, which made it infeasible (Silverbox SNLS) or biased (a simulated rigid axis:
    4.8 kg for 2.5 kg), and these devices have no structural mode whose phase could turn the
    cancelled loop."""
    f, G, fs = bins.f_hz, bins.response, bins.fs_hz
    ref = G if periodic else bins.smoothed  # steady-state periods: the raw mean is already clean
    sw = np.sqrt(bins.log_weight) / bins.sigma
    pw = PENALTY_WEIGHT * np.sqrt(bins.log_weight)

    H = np.abs(G) * (2 * np.pi * f) ** 2
    top = f >= np.quantile(f, 0.8)
    m0 = float(np.median(1.0 / H[top]))
    peak = int(np.argmax(H))
    f_res = float(f[peak]) if 0 < peak < f.size - 1 else f[0] / 10.0
    k0 = m0 * (2 * np.pi * f_res) ** 2

    def resid(theta):
        Gh = cancellation_response(ReducedModel(*np.exp(theta)), f, fs, intersample=bins.intersample)
        r = (Gh - G) * sw
        over = np.abs(1.0 - Gh / ref) - (1.0 - margin)  # |Gf - Ghat| <= (1 - margin)|Gf|
        return np.concatenate([r.real, r.imag, pw * np.maximum(over, 0.0)])

    starts = [np.log([m0, 2 * zeta * np.sqrt(k0 * kscale * m0), k0 * kscale])
              for zeta in (0.02, 0.1, 0.4) for kscale in (1.0, 0.5)]
    best = best_of_starts(resid, starts, max_nfev=300)
    if best is None:
        raise FitError(f"the reduced-model fit did not converge from any starting point; {NO_CONVERGENCE_HINT}")
    model = ReducedModel(*np.exp(best.x))
    Gh = cancellation_response(model, f, fs, intersample=bins.intersample)
    n = 2 * f.size  # the data's residuals, without the penalty's
    sd = standard_errors(best.jac[:n], best.fun[:n])
    p = np.exp(best.x)
    return ReducedFit(model=model, uncertainties={name: float(p[i] * sd[i]) for i, name in enumerate(REDUCED_PARAMETER_NAMES)},
                      band_hz=bins.band_hz, nrmse=relative_rms(Gh, G, bins.magnitude, bins.log_weight),
                      max_overestimate=float(np.max(np.abs(ref - Gh) / np.abs(ref))),
                      max_re_ratio=float(np.max(np.real(Gh / ref))), sign_margin=margin,
                      notes=("no supported full model: Eq. 6's sign rule not imposed",))
