"""Fit of the reduced (cancellation) master model to an ETFE (paper Sec. 5, Fig. 7b, Eq. 6-7).

Reduced model (Fig. 7b, Eq. 7): Ghat = 1/(m s^2 + b s + k), or with its antiresonance factor where
held-out records show it (:class:`sysid.models.ReducedModel`), fitted in the form it runs in: the
filter :func:`sysid.identification.sampled_models.cancellation_filter` makes of it with the chain it
was fitted with, seen through the sensor's own chain (:mod:`sysid.identification.chain_fit`). Two
fits, one for each kind of device; what differs from the full model is said here, the search and its
choice rule are :mod:`sysid.identification.structure_search`'s.

Single mode, or no supported full model
    The ladder of the search over the usable bins of the band (default 0.5-4 x the dominant peak of
    |G| w^2, :mod:`sysid.identification.band`), weighted by the ETFE's own sigma: delay, drive
    pole, the sensor's AC coupling (velocity and acceleration sensors), the drive's roll-off, the
    sensor's low-pass, then the antiresonance factor, each kept when it predicts held-out records
    better. A factor the user declared (``--sensor``, ``--delay-ms``) is held fixed.

Two-mass device (a full model whose structure the data support)
    Default band 0.8 to 3 times the structural resonance, the chain of the full model (its delay,
    drive pole and roll-off, its sensor) kept fixed, weighted least squares emphasising the bins at
    the mode, subject to Eq. 6 keeping its sign on the band (SLSQP),

        min  sum_k w_k |Ghat_T(f_k) - G_k|^2 / (sigma_k^2 + (rho |G_k|)^2)
        s.t. Re(Ghat_F(f_j) / Gf_F(f_j)) <= 1 - SIGN_MARGIN   for every f_j in the band,

    Ghat_T the model as the log measures it, G_k the unsmoothed ETFE, sigma_k, rho and w_k the
    log-frequency weights of :mod:`sysid.identification.bins`, raised by a Gaussian in log
    frequency at the structural mode; Ghat_F and Gf_F the reduced and the full model as filters with
    the same chain (Tustin and ZOH without one), so that the chain cancels from the ratio. Each
    held-out record is predicted by the model refitted the same way to the other records.

The sign rule. With the cancellation the internal loop is L1 ~ (Gf - Ghat) z^-d Gs (Eq. 6); it
keeps the sign of the uncancelled loop where Re((Gf - Ghat)/Gf) = 1 - Re(Ghat/Gf) > 0. The
reference Gf is the full model's response, smooth and noise-free, not the ETFE; SIGN_MARGIN = 10 %
covers the full model's own error and the nonlinear device's departure from it.

Verdict (:func:`sysid.identification.verdicts.cancellation_verdict`): the filter's prediction must
attenuate the held-out records' motion around the mode, 0.8-1.25 x its resonance
(:data:`MODE_BAND`), by at least ``min_attenuation`` and keep Eq. 6's sign against the ETFE.

``teleid fit --loop`` starts from this fit and tunes the model to a contact loop instead
(:func:`sysid.cancellation.loop_tuning.tune_reduced_for_loop`, which also returns a :class:`ReducedFit`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse, RecordSpectra
from sysid.identification.band import BAND_HIGH_FACTOR, BAND_LOW_FACTOR, BandChoice, dominant_mode, reduced_band
from sysid.identification.bins import MIN_FIT_BINS, NO_CONVERGENCE_HINT, FitBins, fit_bins, relative_rms, usable_bins
from sysid.identification.chain_fit import LEAK_FACTOR, OUTPUT_ORDER, ChainData, ChainFit, Context, Structure
from sysid.identification.delay_start import rational_starts, reduced_starts
from sysid.identification.etfe import smoothed_model
from sysid.identification.fitted import FittedChain, fitted_chain
from sysid.identification.full_fit import FullFit
from sysid.identification.heldout import HeldOut, held_out, prediction_scores
from sysid.identification.structure_search import (
    REDUCED_RUNGS,
    Search,
    SearchPlan,
    applicable,
    better,
    noise_floor,
    search,
)
from sysid.identification.uncertainty import covariance
from sysid.identification.verdicts import MIN_ATTENUATION, Quality, cancellation_verdict, median_coherence, sign_check
from sysid.models import REDUCED_PARAMETER_NAMES, MeasurementChain, ReducedModel
from sysid.sampled import tustin_s, zoh_response

__all__ = [
    "MODE_BAND",
    "MODE_EMPHASIS",
    "MODE_WIDTH",
    "SEARCH_MAX_BINS",
    "SIGN_DOUBT",
    "SIGN_MARGIN",
    "ReducedFit",
    "fit_reduced",
]

# Reduced model: Re(Ghat/Gf) <= 1 - SIGN_MARGIN on its band (Eq. 6 keeps its sign). Measured on the
# fixtures (verify's data-based check, smoothed ETFE): 0.05 leaves sign changes in the data of
# data/backlash.h5 at 58, 60 and 71-73 Hz (friction and backlash move the measured response off
# the linear full model by more than 5 % near the mode); 0.1 leaves none on either fixture.
SIGN_MARGIN = 0.1


MODE_EMPHASIS = 10.0  # extra weight at the structural mode in the reduced fit ...


MODE_WIDTH = 0.05  # ... over a Gaussian of this relative width in log frequency


MODE_BAND = (0.8, 1.25)  # the verdict's band around the mode, times its resonance


SEARCH_MAX_BINS = 150  # the search compares structures on at most this many log-spaced bins


SIGN_DOUBT = 2.0  # a choice with a held-out chi2 above this many times the noise floor is tried with the other sign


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
    fitted : FittedChain
        The chain fitted with the model, with its uncertainties (the filter is
        ``cancellation_filter(model, fs, chain=fitted.chain, method=filter_method)``).
    filter_method : {"tustin", "zoh"}
        The discretisation the fit compared with the data, which the filter therefore uses.
    resonance_uncertainty_hz, damping_ratio_uncertainty : float or None
    quality : Quality or None
        The verdict (:mod:`sysid.identification.verdicts`).
    heldout : HeldOut or None
        The held-out figures, the attenuations over the mode band.
    band_reason : str
        Why the band is what it is, in words.
    """

    model: ReducedModel
    uncertainties: dict
    band_hz: tuple[float, float]
    nrmse: float
    max_overestimate: float
    fitted: FittedChain
    max_re_ratio: float = float("nan")
    sign_margin: float = SIGN_MARGIN
    tuned_for_loop: dict | None = None
    notes: tuple = field(default_factory=tuple)
    filter_method: str = "tustin"
    resonance_uncertainty_hz: float | None = None
    damping_ratio_uncertainty: float | None = None
    quality: Quality | None = None
    heldout: HeldOut | None = None
    band_reason: str = ""

    @property
    def chain(self) -> MeasurementChain:
        return self.fitted.chain

    @property
    def structure(self) -> str:
        return self.fitted.structure

    @property
    def verdict(self) -> str | None:
        return None if self.quality is None else self.quality.verdict


def fit_reduced(fr: FrequencyResponse, context: Context | None = None, *, band=None, full: FullFit | None = None,
                margin: float | None = None, delay: bool | None = None,
                min_attenuation: float = MIN_ATTENUATION) -> ReducedFit:
    """Fit Ghat to ``fr`` with the measurement chain the data need (module docstring).

    Parameters
    ----------
    fr : FrequencyResponse
    context : Context, optional
        The chain's polarity and declared factors; default :meth:`Context.of` ``fr``.
    band : (lo_hz, hi_hz), optional
        Default around the mode (:func:`sysid.identification.band.reduced_band`).
    full : FullFit, optional
        The full fit. When its two-mass structure is supported it is the reference Gf of the sign
        constraint and its chain is the reduced model's; otherwise the search for a single mode.
    margin : float, optional
        The constraint is Re(Ghat/Gf) <= 1 - margin on the band; default SIGN_MARGIN (0.1).
    delay : bool or None
        Single-mode fit: None fits the delay when held-out records show it, True always, False never.
    min_attenuation : float
        The verdict's threshold (``teleid fit --min-attenuation``).

    Returns
    -------
    ReducedFit

    Examples
    --------
    A noise-free log of the bundled testbed (structural mode 72.0 Hz): the model is fitted over
    0.8-3 times the mode and keeps Re(Ghat/Gf) at the limit 0.9 there.

    >>> from sysid.identification.chain_fit import Context
    >>> from sysid.identification.etfe import etfe
    >>> from sysid.identification.excitation import SweepDesign, swept_sine
    >>> from sysid.identification.full_fit import fit_full
    >>> from sysid.identification.reduced_fit import fit_reduced
    >>> from sysid.simulated_rig import simulate_master
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> exc = swept_sine(SweepDesign())
    >>> x = simulate_master(DEFAULT_TESTBED.ideal(), exc.force_n, exc.sample_rate_hz)
    >>> fr = etfe(exc.force_n, x, exc.sample_rate_hz)
    >>> red = fit_reduced(fr, Context(5000.0), full=fit_full(fr, Context(5000.0)))
    >>> [round(f) for f in red.band_hz], round(red.model.resonance_hz, 1), round(red.max_re_ratio, 3)
    ([58, 207], 72.6, 0.9)
    """
    context = Context.of(fr) if context is None else context
    usable = usable_bins(fr)
    if band is None:
        choice = _default_band(full, fr, usable)
    else:
        choice = BandChoice((float(band[0]), float(band[1])), "given (--band)")
    bins = fit_bins(fr, choice.band_hz, usable)
    if _two_mass(full):
        assert full is not None
        safe = _fit_sign_safe(bins, fr, full, SIGN_MARGIN if margin is None else float(margin), choice,
                              min_attenuation)
        if full.verdict == "good" or safe.verdict == "good":
            return safe
        # the reference the sign-safe fit is built against misses held-out records, and so does the
        # reduced model made from it: the search for a single mode, judged on the data alone, is
        # kept when it is good
        single = _fit_single_mode(fr, bins, usable, choice, context, delay, min_attenuation)
        return single if single.verdict == "good" else safe
    if band is None:
        choice = _around_the_mode(fr, usable, bins, choice, context)
        bins = fit_bins(fr, choice.band_hz, usable)
    return _fit_single_mode(fr, bins, usable, choice, context, delay, min_attenuation)


def _around_the_mode(fr: FrequencyResponse, usable: np.ndarray, bins: FitBins, choice: BandChoice,
                     context: Context) -> BandChoice:
    """The default band, or BAND_LOW_FACTOR-BAND_HIGH_FACTOR times the mode when the delay grid's
    linear fit over it puts the mode below the band and the usable data reach the mode (no peak of
    |G| w^2 gave the band: a mode less than an octave above the data's lowest bin is not taken
    as a peak)."""
    lo, hi = bins.band_hz
    data = ChainData.from_response(fr, usable & (fr.f_hz >= lo) & (fr.f_hz <= hi), bins.band_hz)
    starts = reduced_starts(data, Structure(delay=True), context, n_keep=1)
    f_res = float(np.exp(starts[0][1])) if starts else np.inf
    lo = BAND_LOW_FACTOR * f_res
    if f_res >= bins.band_hz[0] or np.sum(usable & (fr.f_hz >= lo) & (fr.f_hz <= MODE_BAND[1] * f_res)) < MIN_FIT_BINS:
        return choice
    hi = min(BAND_HIGH_FACTOR * f_res, float(fr.f_hz[usable][-1]))
    first = f"{bins.band_hz[0]:.4g}-{bins.band_hz[1]:.4g} Hz ({choice.reason})"
    return BandChoice((lo, hi), f"{BAND_LOW_FACTOR:g}-{BAND_HIGH_FACTOR:g} x the mode at {f_res:.4g} Hz that a linear "
                                f"fit over {first} puts below it")


def _default_band(full: FullFit | None, fr: FrequencyResponse, usable: np.ndarray) -> BandChoice:
    structural = full.resonances_hz[-1] if full is not None and _two_mass(full) else None
    return reduced_band(fr, usable, dominant_mode(fr, usable), structural_hz=structural)


def _two_mass(full: FullFit | None) -> bool:
    """A full model whose two-mass structure the data support (its verdict good or poor)."""
    return full is not None and full.model is not None and full.structure_supported and len(full.resonances_hz) >= 2


def _mode_band(f_hz: np.ndarray, f_res_hz: float) -> tuple[float, float]:
    """MODE_BAND around the mode, widened to its 5 nearest bins when fewer than 3 lie in it."""
    lo, hi = MODE_BAND[0] * f_res_hz, MODE_BAND[1] * f_res_hz
    if np.sum((f_hz >= lo) & (f_hz <= hi)) < 3:
        near = np.sort(f_hz[np.argsort(np.abs(f_hz - f_res_hz))[:5]])
        lo, hi = min(lo, float(near[0])), max(hi, float(near[-1]))
    return float(lo), float(hi)


# ------------------------------------------------------------------------------------ single mode


def _fit_single_mode(fr: FrequencyResponse, bins: FitBins, usable: np.ndarray, choice: BandChoice, context: Context,
                     delay: bool | None, min_attenuation: float) -> ReducedFit:
    """The search over the band's usable bins, its held-out figures, the sign check and the verdict."""
    lo, hi = bins.band_hz
    data = ChainData.from_response(fr, usable & (fr.f_hz >= lo) & (fr.f_hz <= hi), bins.band_hz)
    context = replace(context, leak_hz=lo / LEAK_FACTOR)
    context, found = _searched(data, context, delay)
    fit = found.chosen.fit
    fit = fit.refit(data, max_nfev=100)  # on every bin of the band, thinned ones as their groups' means
    model = fit.plant
    assert isinstance(model, ReducedModel)
    cov = covariance(fit)
    Gm = fit.response()
    mode_band = _mode_band(data.f_hz, model.resonance_hz)
    heldout = held_out(fit, band_hz=mode_band, smooth=fr.smooth_bins)
    check = sign_check(data.smoothed, data.sigma / np.sqrt(max(fr.smooth_bins, 1)),
                       smoothed_model(fr, data.f_hz, fit.response))
    at_mode = _violations_in(check, data.f_hz, mode_band)
    fitted = fitted_chain(fit, found, cov, delay)
    coherence = median_coherence(data.coherence)
    numbers = {"chi_rms": fit.chi_rms, "chi_median": fit.chi_median, "coherence_median": coherence,
               "n_bins": fit.n_bins, "structure": fit.structure.label(), "sign_violations": check["sign_violations"],
               "sign_violations_at_mode": at_mode}
    quality = cancellation_verdict(attenuation=heldout.attenuation_median, min_attenuation=min_attenuation,
                                   method=heldout.method, sign_violations=at_mode,
                                   coherence=coherence, alternative=fitted.alternative, numbers=numbers,
                                   outside=_mode_outside(data.f_hz, model.resonance_hz))
    notes = _sign_notes(check, data.f_hz)
    sd = _reduced_sd(fit, cov)
    return ReducedFit(
        model=model, uncertainties=sd["parameters"], band_hz=bins.band_hz,
        nrmse=relative_rms(Gm, data.response, np.abs(data.smoothed), bins.log_weight if bins.f_hz.size == data.f_hz.size
                           else _log_weights(data.f_hz)),
        max_overestimate=float(np.max(np.abs(1.0 - Gm / data.smoothed))), fitted=fitted,
        max_re_ratio=check["max_re_ratio"], sign_margin=0.0, notes=notes,
        filter_method=fit.structure.filter_method(fit.context), resonance_uncertainty_hz=sd["resonance_hz"],
        damping_ratio_uncertainty=sd["damping_ratio"], quality=quality, heldout=heldout, band_reason=choice.reason,
    )


def _searched(data: ChainData, context: Context, delay: bool | None) -> tuple[Context, Search]:
    """The search on the band's bins (thinned), run again where its choice misses held-out records
    by more than SIGN_DOUBT times their noise: with the other sign, and from the mode with its
    antiresonance; each kept when it predicts held-out records better by the search's rule."""
    thin = data.thinned(SEARCH_MAX_BINS)
    plan = _plan(data, context, delay)
    found = search(thin, context, plan)
    if not context.polarity_known and _doubtful(found):
        # the polarity test before the fits compares a mode with a delay, a drive pole or a
        # roll-off, which a sign flip can mimic where the chain holds more (an AC coupling and a
        # roll-off both near the band). The sign is the data's, not the options': each sign is
        # judged by the best prediction its search made, a structure the options exclude included
        other = replace(context, polarity=-context.polarity)
        other_plan = _plan(data, other, delay)
        flipped = search(thin, other, other_plan)
        if _best_prediction(flipped) < _best_prediction(found):
            context, found, plan = other, flipped, other_plan
    if _doubtful(found) and any(r.factor == "antiresonance" for r in plan.rungs):
        # a two-mass device's band: the bare mode the ladder starts from may settle on another mode
        # or none, and every factor added to it fits that; from the mode with its antiresonance
        # (the delay grid's start for both) the ladder finds the device's mode
        again = search(thin, context, replace(plan, first=plan.first.plus("antiresonance", 1),
                                              rungs=[r for r in plan.rungs if r.factor != "antiresonance"]))
        if better(again.chosen, found.chosen):
            found = again
    return context, found


def _best_prediction(found: Search) -> float:
    """The lowest held-out chi2 of the structures ``found`` fitted (those the options exclude too)."""
    return min(s.heldout.chi2 for s in found.tried)


def _doubtful(found: Search) -> bool:
    return found.chosen.heldout.chi2 > SIGN_DOUBT * noise_floor(found.chosen.heldout)


def _mode_outside(f_hz: np.ndarray, f_res_hz: float) -> str | None:
    """Words for a fitted mode outside the fit band's data (None when inside): the filter's
    attenuation around the mode, where the internal loop crosses over, is then not measured."""
    if f_hz[0] <= f_res_hz <= f_hz[-1]:
        return None
    return (f"the mode ({f_res_hz:.4g} Hz) lies outside the fit band's data ({f_hz[0]:.4g}-{f_hz[-1]:.4g} Hz): the "
            "filter's attenuation around it is not measured; record data that reach "
            f"{MODE_BAND[0] * f_res_hz:.3g}-{MODE_BAND[1] * f_res_hz:.3g} Hz, or give a --band over it")


def _violations_in(check: dict, f_hz: np.ndarray, band_hz) -> int:
    """The sign rule's violations inside ``band_hz`` (the verdict's band around the mode)."""
    return int(np.sum(check["violating"] & (f_hz >= band_hz[0]) & (f_hz <= band_hz[1])))


def _sign_notes(check: dict, f_hz: np.ndarray) -> tuple[str, ...]:
    """The sign rule's violations anywhere in the fit band, as a note (the verdict weighs those at the mode)."""
    if not check["sign_violations"]:
        return ()
    bad = f_hz[check["violating"]]
    return (f"Eq. 6's sign rule fails against the ETFE on {check['sign_violations']} bin(s) "
            f"({bad[0]:.4g}-{bad[-1]:.4g} Hz): the model over-estimates the response there beyond "
            "its uncertainty, and the cancelled loop changes sign",)


def _plan(data: ChainData, context: Context, delay: bool | None) -> SearchPlan:
    """The reduced model's ladder: bare or delayed first (``delay``), then :data:`REDUCED_RUNGS` (no
    sensor high-pass on a position sensor, none of what the context declares)."""
    rungs = applicable(REDUCED_RUNGS, context, delay)

    def starts(structure: Structure, chosen: ChainFit | None) -> list:
        """The delay grid for the first structure and the delay and pole rungs; a new sensor filter,
        roll-off or antiresonance starts from the chosen fit at a few corners (its delay shortened by
        the new factor's lag), where the grid would only repeat what the chosen fit knows."""
        from sysid.identification.structure_search import extended

        f_lo, f_hi = data.band_hz
        new = set(structure.factors()) - (set() if chosen is None else set(chosen.structure.factors()))
        if chosen is None or new & {"delay", "pole"}:
            out = reduced_starts(data, structure, context, n_keep=2)
            if "pole" in new and chosen is not None:
                # a pole inside or near the band, where its gradient is not lost (a delay takes up the
                # lag of a pole that starts far above the band)
                out += [extended(chosen, structure, pole=k * f_hi) for k in (0.5, 2.0)]
            return out
        corners = {"highpass": (f_lo / 2, f_lo / 6), "rolloff": (0.7 * f_hi, 2 * f_hi), "lowpass": (f_hi, 3 * f_hi),
                   "antiresonance": (f_lo, 2 * f_lo)}
        out = [extended(chosen, structure, **{name: hz}) for name in new for hz in corners[name]]
        return out + rational_starts(data, structure, context)

    first = Structure(delay=delay is True and not context.delay_known)
    return SearchPlan(first=first, rungs=rungs, starts=starts,
                      excluded=frozenset({"delay"}) if delay is False else frozenset(),
                      fit_options={"max_starts": 2, "max_nfev": 150})


def _log_weights(f):
    from sysid.identification.bins import log_weights

    return log_weights(f)


def _reduced_sd(fit: ChainFit, cov: np.ndarray) -> dict:
    """1-sigma of (m, b, k), the resonance and the damping ratio from the covariance of
    theta = (log 1/m, log f_r, log zeta, ...).

    With g = 1/m: log m = -log g, log k = -log g + 2 log f_r + const, log b = log zeta - log g +
    log f_r + const, so their variances are g cov g^T with g = (-1, 0, 0), (-1, 2, 0), (-1, 1, 1)."""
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
    return out


# ------------------------------------------------------------------------------------ two masses


@dataclass(frozen=True)
class _SignSafeProblem:
    """The constrained fit's fixed parts: the bins, the reference, the weights, the bounds."""

    G: np.ndarray  # the band's unsmoothed ETFE
    measured_at_f: Callable[[ReducedModel], np.ndarray]  # its response as the log measures it, at the bins
    filter_at_fc: Callable[[ReducedModel], np.ndarray]  # its filter's response on the constraint's grid
    ref: np.ndarray  # the full model as a filter on that grid
    sw: np.ndarray  # weights
    bounds: list
    f_start: float
    m0: float
    margin: float


def _fit_sign_safe(bins: FitBins, fr: FrequencyResponse, full: FullFit, margin: float, choice: BandChoice,
                   min_attenuation: float) -> ReducedFit:
    """The constrained fit of the module docstring, reference Gf the full model with its chain."""
    assert full.model is not None
    problem = _sign_safe_problem(bins, fr, full, margin)
    theta, feasible = _solve_sign_safe(problem, problem.G)
    model = _reduced_from_theta(theta)
    Gm = problem.measured_at_f(model)
    ratio = problem.filter_at_fc(model) / problem.ref
    max_re = float(np.max(ratio.real))
    notes: list[str] = []
    if not feasible:
        notes.append(f"no 1/(m s^2 + b s + k) keeps Re(Ghat/Gf) <= {1 - margin:g} on the band "
                     f"(closest: {max_re:.3f}); Eq. 6 changes sign somewhere on it")
    heldout = _sign_safe_heldout(problem, fr, bins, theta, model, fr.smooth_bins)
    order = OUTPUT_ORDER[fr.output_kind]
    quality = _cancellation_quality(bins, fr, heldout, lambda f: _as_measured(bins, f, full.chain, order)(model),
                                    min_attenuation)
    chain = full.chain
    # the full fit's structure (its fitted factors; declared ones are the context's), on the reduced plant
    fitted = FittedChain(chain=chain, structure="reduced" + full.structure.removeprefix("full"))
    return ReducedFit(model=model, uncertainties=_uncertainties(model, bins, problem.measured_at_f),
                      band_hz=bins.band_hz, nrmse=relative_rms(Gm, problem.G, bins.magnitude, bins.log_weight),
                      max_overestimate=float(np.max(np.abs(1.0 - ratio))), fitted=fitted, max_re_ratio=max_re,
                      sign_margin=margin, notes=tuple(notes),
                      filter_method="zoh" if chain.has_drive_dynamics or chain.has_sensor_dynamics else "tustin",
                      quality=quality, heldout=heldout, band_reason=choice.reason)


def _sign_safe_problem(bins: FitBins, fr: FrequencyResponse, full: FullFit, margin: float) -> _SignSafeProblem:
    f, G, band = bins.f_hz, bins.response, bins.band_hz
    chain = full.chain
    fc = np.union1d(f, np.geomspace(band[0], band[1], 200))
    H = np.abs(G) * (2 * np.pi * f) ** 2
    top = f >= np.quantile(f, 0.8)
    m0 = float(np.median(1.0 / H[top]))
    f_res = full.resonances_hz[-1]
    emphasis = 1.0 + MODE_EMPHASIS * np.exp(-0.5 * (np.log(f / f_res) / MODE_WIDTH) ** 2)
    f_top = min(band[1], 0.45 * bins.fs_hz)
    bounds = [(np.log(m0 / 10), np.log(m0 * 100)), (np.log(band[0] / 10), np.log(f_top)), (np.log(1e-3), 0.0)]
    return _SignSafeProblem(
        G=G, measured_at_f=_as_measured(bins, f, chain, OUTPUT_ORDER[fr.output_kind]),
        filter_at_fc=_as_filter(bins, fc, chain), ref=_full_as_filter(full, fc, bins.fs_hz, bins.intersample, chain),
        sw=np.sqrt(bins.log_weight * emphasis) / bins.sigma, bounds=bounds,
        f_start=float(np.clip(f_res, np.exp(bounds[1][0]) * 1.01, f_top * 0.99)), m0=m0, margin=margin)


def _solve_sign_safe(problem: _SignSafeProblem, G: np.ndarray, starts=None) -> tuple[np.ndarray, bool]:
    """theta = log(m, f_r, zeta) of the constrained fit to ``G``, and whether it is feasible."""
    from scipy.optimize import minimize

    scale = float(np.sum(np.abs(G * problem.sw) ** 2))

    def objective(theta):
        r = (problem.measured_at_f(_reduced_from_theta(theta)) - G) * problem.sw
        return float(np.sum(r.real**2 + r.imag**2)) / scale

    def slack(theta):
        return (1.0 - problem.margin) - np.real(problem.filter_at_fc(_reduced_from_theta(theta)) / problem.ref)

    if starts is None:
        # Three masses (the high-frequency asymptote's, and heavier: the sign rule wants Ghat below
        # Gf above the mode) at the mode; on the fixtures all nine of (x1, x1.75, x3) x zeta (0.02,
        # 0.1, 0.4) reached the same optimum, zeta 0.02 in the fewest iterations.
        starts = [np.log([problem.m0 * k, problem.f_start, 0.02]) for k in (1.0, 1.0 / 0.57, 3.0)]
    best = None
    with np.errstate(all="ignore"):
        for theta0 in starts:
            try:
                sol = minimize(objective, theta0, method="SLSQP", bounds=problem.bounds,
                               constraints=[{"type": "ineq", "fun": slack}], options={"maxiter": 200, "ftol": 1e-10})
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
    return best[1].x, not best[0][0]


def _sign_safe_heldout(problem: _SignSafeProblem, fr: FrequencyResponse, bins: FitBins, theta: np.ndarray,
                       model: ReducedModel, smooth: int) -> HeldOut:
    """Each held-out record predicted by the constrained fit to the other records (from this solution)."""
    rec = _band_records(fr, bins)
    band = _mode_band(bins.f_hz, model.resonance_hz)
    if rec is None or rec.n_records < 2:
        fit_like = problem.measured_at_f(model)
        A = np.abs(bins.smoothed) / np.maximum(np.abs(bins.smoothed - fit_like), 1e-300)
        sel = (bins.f_hz >= band[0]) & (bins.f_hz <= band[1])
        return HeldOut("in-sample", 1, float("nan"), float("nan"), float("nan"), band, (float(np.median(A[sel])),))
    total_xu, total_uu = rec.sxu.sum(axis=0), rec.suu.sum(axis=0)
    predictions = []
    for r in range(rec.n_records):
        others = problem.G + ((total_xu - rec.sxu[r]) / (total_uu - rec.suu[r]) - total_xu / total_uu)
        theta_r, _ = _solve_sign_safe(problem, others, starts=[theta])
        predictions.append(problem.measured_at_f(_reduced_from_theta(theta_r)))
    return prediction_scores(rec, bins.f_hz, np.array(predictions), band_hz=band, smooth=smooth)


def _band_records(fr: FrequencyResponse, bins: FitBins) -> RecordSpectra | None:
    if fr.records is None:
        return None
    return fr.records.subset(np.isin(fr.f_hz, bins.f_hz))


def _cancellation_quality(bins: FitBins, fr: FrequencyResponse, heldout: HeldOut, measured,
                          min_attenuation: float) -> Quality:
    """:func:`sysid.identification.verdicts.cancellation_verdict` on the band's bins; ``measured``
    maps frequencies [Hz] to the model as the log measures it."""
    Gm = measured(bins.f_hz)
    raw_sigma = np.maximum(np.interp(bins.f_hz, fr.f_hz, fr.uncertainty), 1e-9 * np.abs(bins.smoothed))
    coherence = median_coherence(np.interp(bins.f_hz, fr.f_hz, fr.coherence))
    check = sign_check(bins.smoothed, raw_sigma / np.sqrt(max(fr.smooth_bins, 1)),
                       smoothed_model(fr, bins.f_hz, measured))
    at_mode = _violations_in(check, bins.f_hz, heldout.band_hz or bins.band_hz)
    numbers = {"sign_violations": check["sign_violations"], "sign_violations_at_mode": at_mode,
               "max_re_ratio_etfe": check["max_re_ratio"],
               "coherence_median": coherence,
               "chi_rms": float(np.sqrt(np.mean(np.abs((Gm - bins.response) / raw_sigma) ** 2))),
               "n_bins": int(bins.f_hz.size), "rule": "cancellation (two-mass device)"}
    return cancellation_verdict(attenuation=heldout.attenuation_median, min_attenuation=min_attenuation,
                                method=heldout.method, sign_violations=at_mode, coherence=coherence,
                                alternative=None, numbers=numbers)


def _reduced_from_theta(theta) -> ReducedModel:
    """theta = log(m, f_r, zeta) -> (m, b, k): positive by construction, resonance explicit."""
    return ReducedModel.from_resonance(*np.exp(theta))


def _as_measured(bins: FitBins, f_hz, chain: MeasurementChain, output_order: int):
    """Ghat at ``f_hz`` as the log measures it, for any candidate: the Tustin filter without a
    chain (its points :func:`sysid.sampled.tustin_s` computed once), the exact sampled chain with
    the sensor's derivative, gain and filters otherwise; the continuous model for band-limited data."""
    if not chain.has_drive_dynamics and not chain.has_sensor_dynamics and chain.sensor_latency_s == 0:
        g = chain.polarity * chain.sensor_gain
        plain = _as_filter(bins, f_hz, chain)
        return lambda model: g * plain(model)
    if bins.intersample != "zoh":
        s = 2j * np.pi * np.asarray(f_hz)

        def continuous(model: ReducedModel):
            num, den = chain.apply(*model.tf(), sensor=True)
            return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * chain.measured_delay_s)
        return continuous
    return lambda model: zoh_response(*chain.apply(*model.tf(), sensor=True), f_hz, bins.fs_hz,
                                      delay_s=chain.measured_delay_s, output_order=output_order)


def _as_filter(bins: FitBins, f_hz, chain: MeasurementChain):
    """Ghat at ``f_hz`` as the cancellation filter runs it with ``chain`` (the filter of
    :func:`sysid.identification.sampled_models.cancellation_filter`, position, no sensor)."""
    if bins.intersample != "zoh":
        return lambda model: model.response(f_hz) * np.exp(-2j * np.pi * np.asarray(f_hz) * chain.delay_s)
    if not chain.has_drive_dynamics:
        s = tustin_s(f_hz, bins.fs_hz)
        return lambda model: model.at(s)
    return lambda model: zoh_response(*chain.apply(*model.tf(), sensor=False), f_hz, bins.fs_hz,
                                      delay_s=chain.delay_s)


def _full_as_filter(full: FullFit, f_hz, fs_hz: float, intersample: str, chain: MeasurementChain) -> np.ndarray:
    """The full model with the chain's delay, drive pole and roll-off, exactly sampled, position
    output (the reference of the sign rule)."""
    assert full.model is not None
    num, den = chain.apply(*full.model.tf(), sensor=False)
    if intersample != "zoh":
        s = 2j * np.pi * np.asarray(f_hz)
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * chain.delay_s)
    return zoh_response(num, den, f_hz, fs_hz, delay_s=chain.delay_s)


def _uncertainties(model: ReducedModel, bins: FitBins, measured_at) -> dict[str, float]:
    """1-sigma errors of (m, b, k) from the Jacobian of the unemphasised, unconstrained residuals in
    log parameters (:func:`sysid.identification.least_squares.standard_errors`)."""
    from sysid.identification.least_squares import central_jacobian, standard_errors

    sw0 = np.sqrt(bins.log_weight) / bins.sigma
    p = np.array([model.mass, model.damping, model.stiffness])

    def resid(logp):
        r = (measured_at(ReducedModel(*np.exp(logp))) - bins.response) * sw0
        return np.concatenate([r.real, r.imag])

    sd = standard_errors(central_jacobian(resid, np.log(p)), resid(np.log(p)))
    return {n: float(p[i] * sd[i]) for i, n in enumerate(REDUCED_PARAMETER_NAMES)}
