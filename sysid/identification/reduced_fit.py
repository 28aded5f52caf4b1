"""Fit of the reduced (cancellation) master model to an ETFE (paper Sec. 5, Fig. 7b, Eq. 6-7).

Reduced model (Fig. 7b, Eq. 7): Ghat = 1/(m s^2 + b s + k), fitted in the form it runs in: the
filter :func:`sysid.identification.sampled_models.cancellation_filter` makes of it with the chain it
was fitted with. A bare model runs as its Tustin discretisation at the log's rate (paper Sec. 6),
so the ZOH half-sample delay of the device shows as a residual the fit trades off; a model with a
delay or a drive pole runs as the exact sampled chain e^{-s tau} Ghat(s) D(s), and the fit compares
that chain as the log measures it (with the sensor's derivative and high-pass,
:mod:`sysid.identification.chain_fit`; for a position output without high-pass, the filter's own
response). For band-limited data the continuous model. Two fits, one for each kind of device:

Single mode, or no supported full model (``full`` None or unsupported)
    The ladder of :mod:`sysid.identification.structure_search` over the usable bins of the band,
    weighted by the ETFE's own sigma: the delay is fitted when the phase shows it (``delay=None``),
    always (``True``) or never (``False``); a drive pole and, for velocity and acceleration sensors,
    the sensor's AC coupling when the F test supports them. Uncertainties from the HAC sandwich
    (:mod:`sysid.identification.uncertainty`). Eq. 6's sign rule is then checked against the ETFE
    itself with its uncertainty (:func:`sysid.identification.verdicts.sign_check`).

Two-mass device (a full model whose structure the data support)
    Default band 0.8 to 3 times the structural resonance, the chain of the full model (its delay,
    drive pole and high-pass) kept fixed, weighted least squares emphasising the bins at the mode,
    subject to Eq. 6 keeping its sign on the band (SLSQP),

        min  sum_k w_k |Ghat_T(f_k) - G_k|^2 / (sigma_k^2 + (rho |G_k|)^2)
        s.t. Re(Ghat_F(f_j) / Gf_F(f_j)) <= 1 - SIGN_MARGIN   for every f_j in the band,

    Ghat_T the model as the log measures it, G_k the unsmoothed ETFE, sigma_k, rho and w_k the
    log-frequency weights of :mod:`sysid.identification.bins`, raised by a Gaussian in log
    frequency at the structural mode; Ghat_F and Gf_F the reduced and the full model as filters with
    the same chain (Tustin and ZOH without one), so that the chain cancels from the ratio.

The sign rule. With the cancellation the internal loop is L1 ~ (Gf - Ghat) z^-d Gs (Eq. 6); it
keeps the sign of the uncancelled loop where Re((Gf - Ghat)/Gf) = 1 - Re(Ghat/Gf) > 0. The
reference Gf is the full model's response, smooth and noise-free, not the ETFE; SIGN_MARGIN = 10 %
covers the full model's own error and the nonlinear device's departure from it. On
data/paper-testbed.h5 that gives an attenuation of 4.4-4.5 at the mode and a contact-loop
lambda_max of 29 (a bound |Gf - Ghat| <= 0.95|Gf| instead gives 25 and lets Eq. 6 change sign at
52-67 and 74-77 Hz).

``teleid fit --loop`` starts from this fit and tunes the model to a contact loop instead
(:func:`sysid.cancellation.loop_tuning.tune_reduced_for_loop`, which also returns a :class:`ReducedFit`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.band import BAND_HIGH_FACTOR, BAND_LOW_FACTOR, BandChoice, dominant_mode, reduced_band
from sysid.identification.bins import (
    NO_CONVERGENCE_HINT,
    FitBins,
    fit_bins,
    relative_rms,
    usable_bins,
)
from sysid.identification.chain_fit import OUTPUT_ORDER, SIGMA_FLOOR, ChainData, ChainFit
from sysid.identification.full_fit import FullFit
from sysid.identification.least_squares import central_jacobian, standard_errors
from sysid.identification.sampled_models import full_response
from sysid.identification.structure_search import StructureSearch, search_reduced
from sysid.identification.uncertainty import covariance
from sysid.identification.verdicts import (
    MAX_FULL_NRMSE,
    Quality,
    attenuation_at_mode,
    cancellation_verdict,
    median_coherence,
    sign_check,
    structure_verdict,
)
from sysid.models import REDUCED_PARAMETER_NAMES, MeasurementChain, ReducedModel
from sysid.sampled import default_filter_method, tustin_s, zoh_response

__all__ = [
    "BAND_HIGH_FACTOR",
    "BAND_LOW_FACTOR",
    "MODE_EMPHASIS",
    "MODE_WIDTH",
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


MODE_EMPHASIS = 10.0  # extra weight at the structural mode in the reduced fit ...


MODE_WIDTH = 0.05  # ... over a Gaussian of this relative width in log frequency


@dataclass(frozen=True)
class ReducedFit:
    """Result of :func:`fit_reduced` (and of :func:`sysid.cancellation.loop_tuning.tune_reduced_for_loop`).

    Attributes
    ----------
    model : ReducedModel
    uncertainties : dict
        1-sigma of mass, damping and stiffness, in the log's units.
    band_hz : (lo, hi)
    nrmse : float
        Relative rms misfit over the band (log-frequency weighted).
    max_overestimate, max_re_ratio : float
        max |1 - Ghat/Gf| and max Re(Ghat/Gf) over the band against the sign rule's reference (the
        full model, else the smoothed ETFE).
    chain : MeasurementChain
        The delay, drive pole and sensor high-pass fitted with the model (the filter is
        ``cancellation_filter(model, fs, chain=chain, method=filter_method)``).
    filter_method : {"tustin", "zoh"}
        The discretisation the fit compared with the data, which the filter therefore uses: the
        Tustin map for the bare model, the exact sampled chain for a fitted delay (also one fitted
        at zero), drive pole or, without a full model, a sensor high-pass.
    delay_uncertainty_s, drive_pole_uncertainty_hz : float or None
        1-sigma of the chain's delay and pole (None when not fitted, or fixed from the full model).
    resonance_uncertainty_hz, damping_ratio_uncertainty : float or None
    quality : Quality or None
        The verdict (:mod:`sysid.identification.verdicts`).
    band_reason : str
        Why the band is what it is, in words.
    structure : str
        The fitted structure's label ("reduced", "reduced+delay", ...).
    delay_detected : bool
        The delay was added by the data's F test (not asked for with ``delay=True``).
    """

    model: ReducedModel
    uncertainties: dict
    band_hz: tuple[float, float]
    nrmse: float
    max_overestimate: float
    max_re_ratio: float = float("nan")
    sign_margin: float = SIGN_MARGIN
    tuned_for_loop: dict | None = None
    notes: tuple = field(default_factory=tuple)
    chain: MeasurementChain = field(default_factory=MeasurementChain)
    filter_method: str = "tustin"
    delay_uncertainty_s: float | None = None
    drive_pole_uncertainty_hz: float | None = None
    resonance_uncertainty_hz: float | None = None
    damping_ratio_uncertainty: float | None = None
    quality: Quality | None = None
    band_reason: str = ""
    structure: str = "reduced"
    delay_detected: bool = False

    @property
    def verdict(self) -> str | None:
        return None if self.quality is None else self.quality.verdict

    def to_dict(self) -> dict:
        """MODEL.json's ``reduced`` section."""
        quality = {"nrmse": self.nrmse, "max_overestimate": self.max_overestimate,
                   # Eq. 6 keeps its sign on the band where Re(Ghat/Gf) < 1
                   "max_re_ratio": self.max_re_ratio, "sign_limit": 1.0 - self.sign_margin,
                   "notes": list(self.notes)}
        if self.quality is not None:
            quality.update(self.quality.to_dict())
        return {
            "parameters": self.model.parameters(),
            "uncertainties": self.uncertainties,
            "resonance_hz": self.model.resonance_hz,
            "resonance_uncertainty_hz": self.resonance_uncertainty_hz,
            "damping_ratio": self.model.damping_ratio,
            "damping_ratio_uncertainty": self.damping_ratio_uncertainty,
            "band_hz": list(self.band_hz),
            "band_reason": self.band_reason,
            "structure": self.structure,
            "filter_method": self.filter_method,
            **self.chain.to_dict(delay_uncertainty_s=self.delay_uncertainty_s,
                                 drive_pole_uncertainty_hz=self.drive_pole_uncertainty_hz),
            "delay_detected": self.delay_detected,
            "quality": quality,
            "tuned_for_loop": self.tuned_for_loop,
        }


def default_reduced_band(full: FullFit | None, fr: FrequencyResponse) -> tuple[float, float]:
    """The band the reduced model is fitted over by default (:func:`sysid.identification.band.reduced_band`):
    0.8-3 x the structural resonance of a full model whose structure the data support, else
    0.5-2 x the dominant resonance peak, else the top decade of the usable data."""
    return _default_band(full, fr, usable_bins(fr)).band_hz


def _default_band(full: FullFit | None, fr: FrequencyResponse, usable: np.ndarray) -> BandChoice:
    structural = full.resonances_hz[-1] if full is not None and _two_mass(full) else None
    return reduced_band(fr, usable, dominant_mode(fr, usable), structural_hz=structural)


def _two_mass(full: FullFit | None) -> bool:
    """A full model whose two-mass structure the data support (its verdict good or poor)."""
    return full is not None and full.model is not None and full.structure_supported and len(full.resonances_hz) >= 2


def fit_reduced(fr: FrequencyResponse, *, band=None, full: FullFit | None = None,
                margin: float | None = None, delay: bool | None = None) -> ReducedFit:
    """Fit Ghat = 1/(m s^2 + b s + k) to ``fr`` with the measurement chain the data need (module docstring).

    Parameters
    ----------
    fr : FrequencyResponse
    band : (lo_hz, hi_hz), optional
        Default :func:`default_reduced_band`.
    full : FullFit, optional
        The full fit. When its two-mass structure is supported it is the reference Gf of the sign
        constraint and its chain is the reduced model's; otherwise (and without one) the chain
        ladder for a single mode.
    margin : float, optional
        The constraint is Re(Ghat/Gf) <= 1 - margin on the band; default SIGN_MARGIN (0.1).
    delay : bool or None
        Single-mode fit: None fits the delay when the data show it, True always, False never (then
        the verdict says whether a delay explains the data significantly better).

    Returns
    -------
    ReducedFit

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
    usable = usable_bins(fr)
    if band is None:
        choice = _default_band(full, fr, usable)
    else:
        choice = BandChoice(tuple(float(v) for v in band), "given (--band)")  # type: ignore[arg-type]
    if _two_mass(full):
        assert full is not None
        return _fit_sign_safe(fit_bins(fr, choice.band_hz, usable), fr, full,
                              SIGN_MARGIN if margin is None else float(margin), choice)
    return _fit_single_mode(fr, usable, choice, delay)


# ------------------------------------------------------------------------------------ single mode


def _fit_single_mode(fr: FrequencyResponse, usable: np.ndarray, choice: BandChoice, delay: bool | None) -> ReducedFit:
    """The chain ladder over the band's usable bins, its verdict and the sign check on the ETFE."""
    bins = fit_bins(fr, choice.band_hz, usable)  # checks the band and that it has enough bins
    lo, hi = bins.band_hz
    in_band = usable & (fr.f_hz >= lo) & (fr.f_hz <= hi)
    data = ChainData.from_response(fr, in_band)
    search = search_reduced(data, delay=delay, highpass=OUTPUT_ORDER[fr.output_kind] > 0)
    fit = search.chosen
    model = fit.plant
    assert isinstance(model, ReducedModel)
    sd = _reduced_sd(fit)
    Gm = fit.response()
    sigma_smoothed = data.sigma / np.sqrt(max(fr.smooth_bins, 1))
    check = sign_check(data.smoothed, sigma_smoothed, Gm)
    coherence = median_coherence(data.coherence)
    alternative = search.better_alternative()
    numbers = {
        "chi_rms": fit.chi_rms, "chi_median": fit.chi_median, "coherence_median": coherence,
        "n_bins": fit.n_bins, "structure": fit.structure.label(),
        "alternative": None if alternative is None else {"structure": alternative[0].structure.label(),
                                                         "f_statistic": alternative[1]},
        "f_statistics": {f.structure.label(): _f_against(search, f) for f in search.fits if f is not fit},
        "sign_violations": check["sign_violations"],
    }
    quality = structure_verdict(what="reduced model", chi_rms=fit.chi_rms, chi_median=fit.chi_median,
                                coherence=coherence,
                                alternative=None if alternative is None else (alternative[0].structure.label(),
                                                                              alternative[1]),
                                numbers=numbers)
    notes: list[str] = []
    if check["sign_violations"]:
        bad = data.f_hz[check["violating"]]
        notes.append(f"Eq. 6's sign rule fails against the ETFE on {check['sign_violations']} bin(s) "
                     f"({bad[0]:.4g}-{bad[-1]:.4g} Hz): the model over-estimates the response there beyond "
                     "its uncertainty, and the cancelled loop changes sign")
    chain = fit.chain
    structure = fit.structure
    return ReducedFit(
        model=model, uncertainties=sd["parameters"], band_hz=bins.band_hz,
        nrmse=relative_rms(Gm, data.response, np.abs(data.smoothed), _log_weights(data.f_hz)),
        max_overestimate=float(np.max(np.abs(1.0 - Gm / data.smoothed))), max_re_ratio=check["max_re_ratio"],
        sign_margin=0.0, notes=tuple(notes), chain=chain, filter_method=structure.filter_method,
        delay_uncertainty_s=sd["delay_s"] if structure.delay else None,
        drive_pole_uncertainty_hz=sd["drive_pole_hz"] if structure.pole else None,
        resonance_uncertainty_hz=sd["resonance_hz"], damping_ratio_uncertainty=sd["damping_ratio"],
        quality=quality, band_reason=choice.reason, structure=structure.label(),
        delay_detected=structure.delay and delay is None and _delay_significant(search, sd["delay_s"]),
    )


def _f_against(search: StructureSearch, fit: ChainFit) -> float:
    value = search.f_of(fit.structure)
    return float("nan") if value is None else float(value)


def _delay_significant(search: StructureSearch, delay_sd: float | None) -> bool:
    """The delay is significant when the chosen fit's delay exceeds 3 sigma (the F test chose it)."""
    tau = search.chosen.delay_s
    return bool(delay_sd is not None and np.isfinite(delay_sd) and tau > 3 * delay_sd)


def _log_weights(f):
    from sysid.identification.bins import log_weights

    return log_weights(f)


def _reduced_sd(fit: ChainFit) -> dict:
    """1-sigma of (m, b, k), the resonance, the damping ratio, the delay and the pole from the HAC
    covariance of theta = (log 1/m, log f_r, log zeta, [tau], [log p], [log h]).

    With g = 1/m: log m = -log g, log k = -log g + 2 log f_r + const, log b = log zeta - log g +
    log f_r + const, so their variances are g cov g^T with g = (-1, 0, 0), (-1, 2, 0), (-1, 1, 1)."""
    cov = covariance(fit)
    model = fit.plant
    assert isinstance(model, ReducedModel)
    rows = {"mass": (-1.0, 0.0, 0.0), "damping": (-1.0, 1.0, 1.0), "stiffness": (-1.0, 2.0, 0.0)}
    plant = cov[:3, :3]
    out: dict = {"parameters": {}}
    for name, g in rows.items():
        v = np.asarray(g)
        out["parameters"][name] = float(getattr(model, name) * np.sqrt(max(v @ plant @ v, 0.0)))
    out["resonance_hz"] = float(model.resonance_hz * np.sqrt(max(cov[1, 1], 0.0)))
    out["damping_ratio"] = float(model.damping_ratio * np.sqrt(max(cov[2, 2], 0.0)))
    i = 3
    out["delay_s"] = out["drive_pole_hz"] = None
    if fit.structure.delay:
        out["delay_s"] = float(np.sqrt(max(cov[i, i], 0.0)))
        i += 1
    if fit.structure.pole:
        out["drive_pole_hz"] = float(np.exp(fit.theta[i]) * np.sqrt(max(cov[i, i], 0.0)))
    return out


# ------------------------------------------------------------------------------------ two masses


def _fit_sign_safe(bins: FitBins, fr: FrequencyResponse, full: FullFit, margin: float,
                   choice: BandChoice) -> ReducedFit:
    """The constrained fit of the module docstring, reference Gf the full model with its chain."""
    from scipy.optimize import minimize

    assert full.model is not None
    f, G, fs, band = bins.f_hz, bins.response, bins.fs_hz, bins.band_hz
    chain = full.chain
    fc = np.union1d(f, np.geomspace(band[0], band[1], 200))
    measured_at_f = _as_measured(bins, f, chain, OUTPUT_ORDER[fr.output_kind])
    filter_at_fc = _as_filter(bins, fc, chain)
    ref = _full_as_filter(full, fc, fs, bins.intersample, chain)

    H = np.abs(G) * (2 * np.pi * f) ** 2
    top = f >= np.quantile(f, 0.8)
    m0 = float(np.median(1.0 / H[top]))
    f_res = full.resonances_hz[-1]
    emphasis = 1.0 + MODE_EMPHASIS * np.exp(-0.5 * (np.log(f / f_res) / MODE_WIDTH) ** 2)
    sw = np.sqrt(bins.log_weight * emphasis) / bins.sigma
    scale = float(np.sum(np.abs(G * sw) ** 2))

    def objective(theta):
        r = (measured_at_f(_reduced_from_theta(theta)) - G) * sw
        return float(np.sum(r.real**2 + r.imag**2)) / scale

    def slack(theta):
        return (1.0 - margin) - np.real(filter_at_fc(_reduced_from_theta(theta)) / ref)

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
    Gm = measured_at_f(model)
    nrmse = relative_rms(Gm, G, bins.magnitude, bins.log_weight)
    ratio = filter_at_fc(model) / ref
    max_re = float(np.max(ratio.real))
    notes: list[str] = []
    if not feasible:
        notes.append(f"no 1/(m s^2 + b s + k) keeps Re(Ghat/Gf) <= {1 - margin:g} on the band "
                     f"(closest: {max_re:.3f}); Eq. 6 changes sign somewhere on it")
    quality = _cancellation_quality(bins, fr, full, model, Gm)
    return ReducedFit(model=model, uncertainties=_uncertainties(model, bins, measured_at_f), band_hz=band, nrmse=nrmse,
                      max_overestimate=float(np.max(np.abs(1.0 - ratio))), max_re_ratio=max_re,
                      sign_margin=margin, notes=tuple(notes), chain=chain,
                      filter_method=default_filter_method(chain), quality=quality,
                      band_reason=choice.reason, structure=_chain_label(chain))


def _chain_label(chain: MeasurementChain) -> str:
    parts = ["reduced"] + (["delay"] if chain.delay_s > 0 else []) + (["pole"] if chain.drive_pole_hz else [])
    if chain.highpass_hz:
        parts.append(f"highpass{chain.highpass_order}")
    if chain.lowpass_hz:
        parts.append(f"lowpass{chain.lowpass_order}")
    return "+".join(parts)


def _cancellation_quality(bins: FitBins, fr: FrequencyResponse, full: FullFit, model: ReducedModel, Gm) -> Quality:
    """:func:`sysid.identification.verdicts.cancellation_verdict` on the band's bins."""
    raw_sigma = np.maximum(np.interp(bins.f_hz, fr.f_hz, fr.uncertainty), SIGMA_FLOOR * np.abs(bins.smoothed))
    coherence = median_coherence(np.interp(bins.f_hz, fr.f_hz, fr.coherence))
    sigma_smoothed = raw_sigma / np.sqrt(max(fr.smooth_bins, 1))
    check = sign_check(bins.smoothed, sigma_smoothed, Gm)
    f_res = full.resonances_hz[-1]
    zeta = full.damping_ratios[-1] if full.damping_ratios else 0.02
    A, A_low = attenuation_at_mode(bins.f_hz, bins.response, raw_sigma, Gm, f_res, zeta)
    refuted = None
    if full.verdict == "unsupported":
        refuted = full.message
    elif full.nrmse > MAX_FULL_NRMSE:
        refuted = f"its normalised error {full.nrmse:.2f} exceeds {MAX_FULL_NRMSE}"
    elif full.alternative is not None:
        label, F = full.alternative
        refuted = f"the {label} structure explains the data significantly better (F = {F:.3g})"
    numbers = {"attenuation_at_mode": A, "attenuation_at_mode_low": A_low, "sign_violations": check["sign_violations"],
               "max_re_ratio_etfe": check["max_re_ratio"], "coherence_median": coherence,
               "chi_rms": float(np.sqrt(np.mean(np.abs((Gm - bins.response) / raw_sigma) ** 2))),
               "n_bins": int(bins.f_hz.size), "rule": "cancellation (two-mass device)"}
    return cancellation_verdict(full_refuted=refuted, attenuation_low=A_low, sign_violations=check["sign_violations"],
                                coherence=coherence, numbers=numbers)


def _reduced_from_theta(theta) -> ReducedModel:
    """theta = log(m, f_r, zeta) -> (m, b, k): positive by construction, resonance explicit."""
    return ReducedModel.from_resonance(*np.exp(theta))


def _as_measured(bins: FitBins, f_hz, chain: MeasurementChain, output_order: int):
    """Ghat at ``f_hz`` as the log measures it, for any candidate: the Tustin filter without a
    chain (its points :func:`sysid.sampled.tustin_s` computed once), the exact sampled chain with
    the sensor's derivative and high-pass otherwise; the continuous model for band-limited data."""
    if chain.delay_s == 0 and chain.drive_pole_hz is None and not chain.has_sensor_dynamics:
        return _as_filter(bins, f_hz, chain)
    if bins.intersample != "zoh":
        s = 2j * np.pi * np.asarray(f_hz)

        def continuous(model: ReducedModel):
            num, den = chain.apply(*model.tf(), sensor=True)
            return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * chain.delay_s)
        return continuous
    return lambda model: zoh_response(*chain.apply(*model.tf(), sensor=True), f_hz, bins.fs_hz,
                                      delay_s=chain.delay_s, output_order=output_order)


def _as_filter(bins: FitBins, f_hz, chain: MeasurementChain):
    """Ghat at ``f_hz`` as the cancellation filter runs it with ``chain`` (the filter of
    :func:`sysid.identification.sampled_models.cancellation_filter`, position, no sensor)."""
    if bins.intersample != "zoh":
        return lambda model: model.response(f_hz) * np.exp(-2j * np.pi * np.asarray(f_hz) * chain.delay_s)
    if default_filter_method(chain) == "tustin":
        s = tustin_s(f_hz, bins.fs_hz)
        return lambda model: model.at(s)
    return lambda model: zoh_response(*chain.apply(*model.tf(), sensor=False), f_hz, bins.fs_hz,
                                      delay_s=chain.delay_s)


def _full_as_filter(full: FullFit, f_hz, fs_hz: float, intersample: str, chain: MeasurementChain) -> np.ndarray:
    """The full model with the chain's delay and drive pole, ZOH-sampled, position output (the
    reference of the sign rule)."""
    assert full.model is not None
    if chain.drive_pole_hz is None:
        return full_response(full.model, f_hz, fs_hz, chain.delay_s, intersample=intersample)
    num, den = chain.apply(*full.model.tf(), sensor=False)
    if intersample != "zoh":
        s = 2j * np.pi * np.asarray(f_hz)
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * chain.delay_s)
    return zoh_response(num, den, f_hz, fs_hz, delay_s=chain.delay_s)


def _uncertainties(model: ReducedModel, bins: FitBins, measured_at) -> dict[str, float]:
    """1-sigma errors of (m, b, k) from the Jacobian of the unemphasised, unconstrained residuals in
    log parameters (:func:`sysid.identification.least_squares.standard_errors`)."""
    sw0 = np.sqrt(bins.log_weight) / bins.sigma
    p = np.array([model.mass, model.damping, model.stiffness])

    def resid(logp):
        r = (measured_at(ReducedModel(*np.exp(logp))) - bins.response) * sw0
        return np.concatenate([r.real, r.imag])

    sd = standard_errors(central_jacobian(resid, np.log(p)), resid(np.log(p)))
    return {n: float(p[i] * sd[i]) for i, n in enumerate(REDUCED_PARAMETER_NAMES)}

