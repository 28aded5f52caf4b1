"""Fit of the reduced (cancellation) master model to an ETFE (paper Sec. 5, Fig. 7b, Eq. 6-7).

Ghat = 1/(m s^2 + b s + k) with the chain's factors the data show, fitted as the filter it runs
as, seen through the sensor. A single mode: the table of structures over 0.5-4 x the peak of
|G| w^2. A two-mass device: over 0.8-3 x the structural resonance, the full model's chain kept,

    min  sum_k w_k |Ghat_T(f_k) - G_k|^2 / (sigma_k^2 + (rho |G_k|)^2)
    s.t. Re(r_j) <= 1 - SIGN_MARGIN  or  |1 - r_j| <= 1 / (CONSEQUENCE_MARGIN A)   for every f_j in the band

with r = Ghat_F / Gf_F (SLSQP; Ghat_T as the log measures it, w_k log weights raised at the mode,
Ghat_F and Gf_F as filters, A the verdict's --min-attenuation): the cancelled loop (Gf - Ghat) z^-d Gs
(Eq. 6) keeps its sign where 1 - Re(r) > 0, and where an over-estimate reverses it the residual stays
CONSEQUENCE_MARGIN times below what the verdict tolerates (Eq. 6's rule by its consequence: on the
paper's fixture Re(r) <= 0.9 everywhere held the held-out attenuation to 3.72, the rule by
consequence reaches 8.93).
Two second runs: the table with the other sign when the polarity was read from the data and the
choice misses by SIGN_DOUBT times the noise; the single-mode table when the sign-safe fit is not
good (its choice replaces it when good).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from sysid.attenuation import resolution_hz
from sysid.chain import Antiresonance, Chain, Delay, DrivePole, DriveRolloff, Reading, SensorHighpass
from sysid.errors import FitError, ParameterError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.band import BAND_HIGH_FACTOR, BAND_LOW_FACTOR, BandChoice, dominant_mode, reduced_band
from sysid.identification.bins import MIN_FIT_BINS, NO_CONVERGENCE_HINT, Bins, relative_rms, usable_bins
from sysid.identification.etfe import smoothed_model
from sysid.identification.fit import Context, Structure, by_initial_cost, responses
from sysid.identification.full_fit import FullFit
from sysid.identification.heldout import (
    HeldOut,
    attenuations,
    fold_predictions,
    held_out,
    noise_floor,
    prediction_scores,
    systematic_scale,
)
from sysid.identification.starts import DelayGrid
from sysid.identification.table import FittedChain, Table, TablePlan, extended, fit_table, fitted_chain, rows
from sysid.identification.uncertainty import covariance, sandwich
from sysid.identification.verdicts import MIN_ATTENUATION, Quality, cancellation_verdict, median_coherence, sign_check
from sysid.models import ReducedModel
from sysid.sampled import filter_response

__all__ = ["CONSEQUENCE_MARGIN", "LEAK_FACTOR", "MODE_BAND", "MODE_EMPHASIS", "MODE_WIDTH", "SEARCH_MAX_BINS",
           "SIGN_DOUBT", "SIGN_MARGIN", "ReducedFit", "fit_reduced", "polarity"]

# Re(Ghat/Gf) <= 1 - SIGN_MARGIN where the sign is kept: 0.05 left sign changes against the ETFE
# of data/backlash.h5 at 58, 60 and 71-73 Hz; 0.1 none on either fixture.
SIGN_MARGIN = 0.1
CONSEQUENCE_MARGIN = 1.25  # where Re(r) > 1 - SIGN_MARGIN, |1 - r| at most 1 / (this x the verdict's threshold)
MODE_EMPHASIS = 10.0  # extra weight at the structural mode in the sign-safe fit ...
MODE_WIDTH = 0.05  # ... over a Gaussian of this relative width in log frequency
MODE_BAND = (0.8, 1.25)  # the verdict's band around the mode, times its resonance
SEARCH_MAX_BINS = 150  # the table compares structures on at most this many log-spaced bins
SIGN_DOUBT = 2.0  # a choice with a held-out chi2 above this many times the noise floor is tried with the other sign
LEAK_FACTOR = 10.0  # an antiresonance factor's leak starts this factor below the band
HIDDEN_ANTIRESONANCE = 1 / 3  # data starting above this fraction of the peak may hide an antiresonance
# each new factor's own corners, times the band's lower edge (high-pass, antiresonance) or upper edge
CORNERS = {SensorHighpass: (0.5, 1 / 6), DriveRolloff: (0.7, 2.0), Antiresonance: (1.0, 2.0)}


@dataclass(frozen=True)
class ReducedFit:
    """Result of :func:`fit_reduced` (and of :func:`sysid.cancellation.loop_tuning.tune_reduced_for_loop`)."""

    model: ReducedModel
    uncertainties: dict  # 1-sigma of mass, damping and stiffness
    band_hz: tuple[float, float]
    nrmse: float  # the log-weighted relative misfit
    max_overestimate: float  # max |1 - Ghat/Gf| over the band
    fitted: FittedChain  # the chain: the filter is fitted.chain.filter(model, fs)
    max_re_ratio: float = float("nan")  # max Re(Ghat/Gf) over the band
    sign_margin: float = SIGN_MARGIN
    tuned_for_loop: dict | None = None
    notes: tuple = field(default_factory=tuple)
    filter_method: str = "tustin"  # the discretisation compared with the data, which the filter uses
    resonance_uncertainty_hz: float | None = None
    damping_ratio_uncertainty: float | None = None
    quality: Quality | None = None
    heldout: HeldOut | None = None
    band_reason: str = ""

    @property
    def chain(self) -> Chain:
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
    """Fit Ghat to ``fr`` with the chain the data need (module docstring); ``full``, when its two-mass
    structure is supported, is the sign constraint's reference, ``margin`` the constraint's; ``delay``
    None fits a delay where held-out records show one, True always, False never.

    Examples
    --------
    A noise-free log of the bundled testbed: fitted over 0.8-3 x the 72 Hz mode, Re(Ghat/Gf) at 0.9.

    >>> from sysid.identification.etfe import etfe
    >>> from sysid.identification.excitation import SweepDesign, swept_sine
    >>> from sysid.identification.fit import Context
    >>> from sysid.identification.full_fit import fit_full
    >>> from sysid.identification.reduced_fit import fit_reduced
    >>> from sysid.simulated_rig import simulate_master
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> exc = swept_sine(SweepDesign())
    >>> x = simulate_master(DEFAULT_TESTBED.ideal(), exc.force_n, exc.sample_rate_hz)
    >>> fr = etfe(exc.force_n, x, exc.sample_rate_hz)
    >>> red = fit_reduced(fr, Context(5000.0), full=fit_full(fr, Context(5000.0)))
    >>> [round(f) for f in red.band_hz], round(red.model.resonance_hz, 1), round(red.max_re_ratio, 3)
    ([58, 207], 72.1, 1.352)
    """
    context = Context.of(fr) if context is None else context
    usable = usable_bins(fr)
    if band is None:
        structural = full.resonances_hz[-1] if full is not None and _two_mass(full) else None
        choice = reduced_band(fr, usable, dominant_mode(fr, usable), structural_hz=structural)
    else:
        choice = BandChoice((float(band[0]), float(band[1])), "given (--band)")
    if _two_mass(full):
        assert full is not None
        safe = _fit_sign_safe(Bins.of(fr, choice.band_hz, usable), fr, full,
                              SIGN_MARGIN if margin is None else float(margin), choice, min_attenuation,
                              context.settled)
        if safe.verdict == "good":
            return safe
        single = _fit_single_mode(fr, usable, choice, context, delay, min_attenuation)
        return single if single.verdict == "good" else safe
    if band is None:
        choice = _around_the_mode(fr, usable, choice, context)
    return _fit_single_mode(fr, usable, choice, context, delay, min_attenuation)


def _around_the_mode(fr: FrequencyResponse, usable: np.ndarray, choice: BandChoice, context: Context) -> BandChoice:
    """The default band, or 0.8-3 x the mode when the delay grid puts it below the band and the data reach it."""
    bins = Bins.of(fr, choice.band_hz, usable)
    starts = DelayGrid(bins, context).reduced_starts(Structure.of("reduced", Delay), n_keep=1)
    f_res = float(np.exp(starts[0][1])) if starts else np.inf
    lo = BAND_LOW_FACTOR * f_res
    if f_res >= bins.band_hz[0] or np.sum(usable & (fr.f_hz >= lo) & (fr.f_hz <= MODE_BAND[1] * f_res)) < MIN_FIT_BINS:
        return choice
    hi = min(BAND_HIGH_FACTOR * f_res, float(fr.f_hz[usable][-1]))
    first = f"{bins.band_hz[0]:.4g}-{bins.band_hz[1]:.4g} Hz ({choice.reason})"
    return BandChoice((lo, hi), f"{BAND_LOW_FACTOR:g}-{BAND_HIGH_FACTOR:g} x the mode at {f_res:.4g} Hz that a linear "
                                f"fit over {first} puts below it")


def _two_mass(full: FullFit | None) -> bool:
    """A full model whose two-mass structure the data support (verdict good or poor)."""
    return full is not None and full.model is not None and full.structure_supported and len(full.resonances_hz) >= 2


def _mode_band(f_hz: np.ndarray, f_res_hz: float) -> tuple[float, float]:
    """MODE_BAND around the mode, widened to its 5 nearest bins when fewer than 3 lie in it."""
    lo, hi = MODE_BAND[0] * f_res_hz, MODE_BAND[1] * f_res_hz
    if np.sum((f_hz >= lo) & (f_hz <= hi)) < 3:
        near = np.sort(f_hz[np.argsort(np.abs(f_hz - f_res_hz))[:5]])
        lo, hi = min(lo, float(near[0])), max(hi, float(near[-1]))
    return float(lo), float(hi)


def polarity(bins: Bins, context: Context) -> int:
    """The chain's sign: the one with which a mode with a delay (and a lag) predicts held-out records better."""
    thin = bins.thinned(SEARCH_MAX_BINS)
    core = [Structure.of("reduced", Delay), Structure.of("reduced", Delay, DrivePole),
            Structure.of("reduced", Delay, DriveRolloff)]
    best = {}
    for sign in (1, -1):
        signed = context.with_polarity(sign)
        grid = DelayGrid(thin, signed)

        def starts(row, subs, new, grid=grid, signed=signed):
            return by_initial_cost(thin, row, signed, grid.reduced_starts(row, n_keep=2))[:1]

        try:
            best[sign] = fit_table(thin, signed, TablePlan(core, starts, max_nfev=60)).best_prediction()
        except FitError:
            best[sign] = np.inf
    return -1 if best[-1] < best[1] else 1


def _antiresonance_applies(fr: FrequencyResponse, usable: np.ndarray, context: Context) -> bool:
    """Unless one peak shows no antiresonance below it, down to HIDDEN_ANTIRESONANCE, and no high-pass hides it."""
    mode = dominant_mode(fr, usable)
    if not mode.found or mode.structural:
        return True
    hidden = fr.f_hz[usable][0] > HIDDEN_ANTIRESONANCE * mode.frequency_hz
    return hidden or (context.output_order > 0 and not context.declares(SensorHighpass))


def _fit_single_mode(fr: FrequencyResponse, usable: np.ndarray, choice: BandChoice, context: Context,
                     delay: bool | None, min_attenuation: float) -> ReducedFit:
    """The table over the band's usable bins, its held-out figures, the sign check and the verdict."""
    bins = Bins.of(fr, choice.band_hz, usable)
    context = replace(context, leak_hz=bins.band_hz[0] / LEAK_FACTOR)
    context, table = _tabled(bins, context, delay, _antiresonance_applies(fr, usable, context))
    fit = table.chosen.fit.refit(bins, max_nfev=100)  # on every bin, thinned ones as their groups' means
    model = fit.plant
    assert isinstance(model, ReducedModel)
    mode_band = _mode_band(bins.f_hz, model.resonance_hz)
    heldout = held_out(fit, band_hz=mode_band, resolution_hz=resolution_hz(mode_band, model.resonance_hz,
                                                                           model.damping_ratio),
                       readings=fit.chain.readings(context.settled), exported=_as_exported(fit.chain, model, bins))
    cov = covariance(fit) * systematic_scale(heldout) ** 2
    check = sign_check(bins.smoothed, bins.sigma / np.sqrt(bins.smooth_bins),
                       smoothed_model(fr, bins.f_hz, fit.response), min_attenuation)
    fitted = fitted_chain(fit, table, cov, delay)
    numbers = {"chi_rms": fit.chi_rms, "chi_median": fit.chi_median, "n_bins": bins.n,
               "structure": fit.structure.label(), "sign_violations": check["sign_violations"]}
    quality = _cancellation_quality(bins, heldout, check, min_attenuation, numbers, fitted.alternative,
                                    _mode_outside(bins.f_hz, model.resonance_hz))
    sd = _reduced_sd(model, cov, -1.0)
    Gm = fit.response()
    return ReducedFit(
        model=model, uncertainties=sd["parameters"], band_hz=bins.band_hz,
        nrmse=relative_rms(Gm, bins.response, bins.magnitude, bins.log_weight),
        max_overestimate=float(np.max(np.abs(1.0 - Gm / bins.smoothed))), fitted=fitted,
        max_re_ratio=check["max_re_ratio"], sign_margin=0.0, notes=_sign_notes(check, bins.f_hz),
        filter_method=fit.chain.filter_method, resonance_uncertainty_hz=sd["resonance_hz"],
        damping_ratio_uncertainty=sd["damping_ratio"], quality=quality, heldout=heldout, band_reason=choice.reason)


def _tabled(bins: Bins, context: Context, delay: bool | None, antiresonance: bool) -> tuple[Context, Table]:
    """The table on the band's thinned bins, fitted again with the other sign when in doubt."""
    thin = bins.thinned(SEARCH_MAX_BINS)
    table = fit_table(thin, context, _plan(thin, context, delay, antiresonance))
    if not context.polarity_known and table.chosen.chi2 > SIGN_DOUBT * noise_floor(table.chosen.heldout):
        # the polarity test compares a mode with a delay, a pole or a roll-off, which a sign flip can
        # mimic where the chain holds more (an AC coupling and a roll-off both near the band); the
        # sign is judged by the best prediction each table made, an excluded row included
        other = context.with_polarity(-context.polarity)
        flipped = fit_table(thin, other, _plan(thin, other, delay, antiresonance))
        if flipped.best_prediction() < table.best_prediction():
            return other, flipped
    return context, table


def _plan(bins: Bins, context: Context, delay: bool | None, antiresonance: bool) -> TablePlan:
    grid = DelayGrid(bins, context)
    f_lo, f_hi = bins.band_hz

    def starts(row: Structure, subs: list, new: set) -> list:
        """The grid's minima for the first row, a new delay and a row with an antiresonance (with the
        rational start of every factor); a new pole, antiresonance, high-pass or roll-off at its corners."""
        parent = subs[0] if subs else None
        out: list = []
        if parent is None or Delay in new or row.get(Antiresonance):
            out += grid.reduced_starts(row, n_keep=2)
        if parent is None:
            return out
        if DrivePole in new:
            out += [extended(parent, row, pole=k * f_hi) for k in (0.5, 2.0)]
        if Antiresonance in new:
            out += [extended(parent, row, antiresonance=k * f_lo) for k in CORNERS[Antiresonance]]
        if row.get(Antiresonance):
            out += grid.rational_starts(row)
        for kind in new & {SensorHighpass, DriveRolloff}:
            out += [extended(parent, row, **{kind.LABEL: k * (f_lo if kind is SensorHighpass else f_hi)})
                    for k in CORNERS[kind]]
        return out

    excluded = frozenset({Delay}) if delay is False else frozenset()
    return TablePlan(rows("reduced", context, delay=delay, antiresonance=antiresonance), starts, excluded,
                     max_nfev=60)


def _reduced_sd(model: ReducedModel, cov: np.ndarray, sign: float) -> dict:
    """1-sigma of (m, b, k), the resonance and the damping ratio from the covariance of (sign log m,
    log f_r, log zeta): log k = log m + 2 log f_r + c, log b = log m + log f_r + log zeta + c."""
    rows_ = {"mass": (sign, 0.0, 0.0), "damping": (sign, 1.0, 1.0), "stiffness": (sign, 2.0, 0.0)}
    plant = cov[:3, :3]
    out: dict = {"parameters": {}}
    for name, g in rows_.items():
        v = np.asarray(g)
        out["parameters"][name] = float(getattr(model, name) * np.sqrt(max(v @ plant @ v, 0.0)))
    out["resonance_hz"] = float(model.resonance_hz * np.sqrt(max(cov[1, 1], 0.0)))
    out["damping_ratio"] = float(model.damping_ratio * np.sqrt(max(cov[2, 2], 0.0)))
    return out


def _mode_outside(f_hz: np.ndarray, f_res_hz: float) -> str | None:
    """Words for a fitted mode outside the fit band's data, whose attenuation is not measured."""
    if f_hz[0] <= f_res_hz <= f_hz[-1]:
        return None
    return (f"the mode ({f_res_hz:.4g} Hz) lies outside the fit band's data ({f_hz[0]:.4g}-{f_hz[-1]:.4g} Hz): the "
            "filter's attenuation around it is not measured; record data that reach "
            f"{MODE_BAND[0] * f_res_hz:.3g}-{MODE_BAND[1] * f_res_hz:.3g} Hz, or give a --band over it")


def _sign_notes(check: dict, f_hz: np.ndarray) -> tuple[str, ...]:
    """The sign rule's violations anywhere in the band, as a note."""
    if not check["sign_violations"]:
        return ()
    bad = f_hz[check["violating"]]
    return (f"Eq. 6's sign rule fails against the ETFE on {check['sign_violations']} bin(s) "
            f"({bad[0]:.4g}-{bad[-1]:.4g} Hz): the model over-estimates the response there beyond "
            "its uncertainty, and the cancelled loop changes sign",)


@dataclass(frozen=True)
class _SignSafeProblem:
    """The constrained fit's fixed parts; theta = log(m, f_r, zeta)."""

    bins: Bins
    measured: Callable[[np.ndarray], np.ndarray]  # theta rows -> the model as the log measures it, at the bins
    as_filter: Callable[[np.ndarray], np.ndarray]  # theta rows -> its filter on the constraint's grid
    ref: np.ndarray  # the full model as a filter on that grid
    sw: np.ndarray  # weights
    bounds: list
    f_start: float
    m0: float
    margin: float
    tolerated: float  # |1 - r| allowed where the sign is reversed


def _reduced_theta(theta: np.ndarray) -> np.ndarray:
    """log(m, f_r, zeta) rows -> the fit's reduced theta (log 1/m, log f_r, log zeta)."""
    t = np.atleast_2d(np.asarray(theta, dtype=float)).copy()
    t[:, 0] = -t[:, 0]
    return t


def _sign_safe_problem(bins: Bins, full: FullFit, margin: float, min_attenuation: float) -> _SignSafeProblem:
    f, G, band = bins.f_hz, bins.response, bins.band_hz
    chain = full.chain
    fc = np.union1d(f, np.geomspace(band[0], band[1], 200))
    measured_ctx = Context(bins.fs_hz, bins.output_order, bins.intersample, fixed=chain)
    filter_ctx = Context(bins.fs_hz, 0, bins.intersample, fixed=chain.device())
    mode = Structure("reduced")
    assert full.model is not None
    ref = chain.device().response(full.model, fc, bins.fs_hz, intersample=bins.intersample, sensor=False)
    H = np.abs(G) * (2 * np.pi * f) ** 2
    m0 = float(np.median(1.0 / H[f >= np.quantile(f, 0.8)]))
    f_res = full.resonances_hz[-1]
    emphasis = 1.0 + MODE_EMPHASIS * np.exp(-0.5 * (np.log(f / f_res) / MODE_WIDTH) ** 2)
    f_top = min(band[1], 0.45 * bins.fs_hz)
    bounds = [(np.log(m0 / 10), np.log(m0 * 100)), (np.log(band[0] / 10), np.log(f_top)), (np.log(1e-3), 0.0)]
    return _SignSafeProblem(
        bins=bins, measured=lambda t: responses(mode, _reduced_theta(t), f, measured_ctx, bins.f_spread),
        as_filter=lambda t: responses(mode, _reduced_theta(t), fc, filter_ctx), ref=ref,
        sw=np.sqrt(bins.log_weight * emphasis) / bins.floored_sigma, bounds=bounds,
        f_start=float(np.clip(f_res, np.exp(bounds[1][0]) * 1.01, f_top * 0.99)), m0=m0, margin=margin,
        tolerated=1.0 / (CONSEQUENCE_MARGIN * min_attenuation))


def _slack(problem: _SignSafeProblem, theta) -> np.ndarray:
    """Per constraint frequency, how far the filter is inside the rule (module docstring): the larger
    of the sign's margin and the reversed residual's."""
    r = problem.as_filter(theta)[0] / problem.ref
    return np.maximum((1.0 - problem.margin) - np.real(r), problem.tolerated - np.abs(1.0 - r))


def _solve_sign_safe(problem: _SignSafeProblem) -> tuple[np.ndarray, bool]:
    """theta = log(m, f_r, zeta) of the constrained fit, and whether it is feasible."""
    from scipy.optimize import minimize

    G = problem.bins.response
    scale = float(np.sum(np.abs(G * problem.sw) ** 2))

    def objective(theta):
        r = (problem.measured(theta)[0] - G) * problem.sw
        return float(np.sum(r.real**2 + r.imag**2)) / scale

    # The high-frequency asymptote's mass and heavier ones (the sign rule wants Ghat below Gf above the
    # mode); on the fixtures every zeta 0.02-0.4 reached the same optimum, 0.02 in the fewest steps.
    best = None
    with np.errstate(all="ignore"):
        for k in (1.0, 1.0 / 0.57, 3.0):
            try:
                sol = minimize(objective, np.log([problem.m0 * k, problem.f_start, 0.02]), method="SLSQP",
                               bounds=problem.bounds, options={"maxiter": 200, "ftol": 1e-10},
                               constraints=[{"type": "ineq", "fun": lambda t: _slack(problem, t)}])
            except (ValueError, np.linalg.LinAlgError):
                continue
            if not np.all(np.isfinite(sol.x)) or not np.isfinite(sol.fun):
                continue
            feasible = float(np.min(_slack(problem, sol.x))) >= -1e-6
            key = (not feasible, sol.fun if feasible else -float(np.min(_slack(problem, sol.x))))
            if best is None or key < best[0]:
                best = (key, sol)
    if best is None:
        raise FitError(f"the reduced-model fit did not converge from any starting point; {NO_CONVERGENCE_HINT}")
    return best[1].x, not best[0][0]


def _slack_jacobian(problem: _SignSafeProblem, theta: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """(constraints, P) central-difference Jacobian of :func:`_slack`."""
    return np.stack([(_slack(problem, theta + step * e) - _slack(problem, theta - step * e)) / (2 * step)
                     for e in np.eye(theta.size)], axis=1)


def _weighted_jacobian(function, theta: np.ndarray, w: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """(2n, P) central-difference Jacobian of w * function(theta), real rows then imaginary."""
    P = theta.size
    rows_ = np.vstack([theta + step * np.eye(P), theta - step * np.eye(P)])
    M = function(rows_) * w[None, :]
    d = (M[:P] - M[P:]) / (2 * step)
    return np.concatenate([d.real, d.imag], axis=1).T


def _fit_sign_safe(bins: Bins, fr: FrequencyResponse, full: FullFit, margin: float, choice: BandChoice,
                   min_attenuation: float, settled: frozenset) -> ReducedFit:
    """The constrained fit of the module docstring, its held-out figures and verdict."""
    problem = _sign_safe_problem(bins, full, margin, min_attenuation)
    theta, feasible = _solve_sign_safe(problem)
    model = ReducedModel.from_resonance(*np.exp(theta))
    Gm = problem.measured(theta)[0]
    ratio = problem.as_filter(theta)[0] / problem.ref
    max_re = float(np.max(ratio.real))
    notes = () if feasible else (f"no 1/(m s^2 + b s + k) keeps Re(Ghat/Gf) <= {1 - margin:g} on the band where "
                                 f"|1 - Ghat/Gf| exceeds {problem.tolerated:.3g} (closest: max Re {max_re:.3f}); "
                                 "Eq. 6 changes sign somewhere on it at a cost",)
    heldout = _sign_safe_heldout(problem, theta, model, full.chain.readings(settled),
                                 _as_exported(full.chain, model, bins))
    chain_fn = Context(bins.fs_hz, bins.output_order, bins.intersample, fixed=full.chain)
    measured = lambda f: responses(Structure("reduced"), _reduced_theta(theta), f, chain_fn)[0]  # noqa: E731
    check = sign_check(bins.smoothed, bins.sigma / np.sqrt(bins.smooth_bins), smoothed_model(fr, bins.f_hz, measured),
                       min_attenuation)
    chi_rms = float(np.sqrt(np.mean(np.abs((measured(bins.f_hz) - bins.response) / bins.sigma) ** 2)))
    quality = _cancellation_quality(bins, heldout, check, min_attenuation,
                                    {"sign_violations": check["sign_violations"], "chi_rms": chi_rms, "n_bins": bins.n,
                                     "rule": "cancellation (two-mass device)"},
                                    outside=_mode_outside(bins.f_hz, model.resonance_hz))
    # the full fit's structure (its fitted factors; declared ones are the context's), on the reduced plant
    fitted = FittedChain(chain=full.chain, structure="reduced" + full.structure.removeprefix("full"))
    sd = _reduced_sd(model, _sign_safe_covariance(problem, theta), 1.0)
    return ReducedFit(model=model, uncertainties=sd["parameters"], band_hz=bins.band_hz,
                      nrmse=relative_rms(Gm, bins.response, bins.magnitude, bins.log_weight),
                      max_overestimate=float(np.max(np.abs(1.0 - ratio))), fitted=fitted, max_re_ratio=max_re,
                      sign_margin=margin, notes=notes, filter_method=full.chain.filter_method,
                      resonance_uncertainty_hz=sd["resonance_hz"], damping_ratio_uncertainty=sd["damping_ratio"],
                      quality=quality, heldout=heldout, band_reason=choice.reason)


def _sign_safe_heldout(problem: _SignSafeProblem, theta: np.ndarray, model: ReducedModel,
                       readings: tuple[Reading, ...], exported) -> HeldOut:
    """Each held-out record predicted by the Gauss-Newton step, confined to the active constraints."""
    bins, rec = problem.bins, problem.bins.records
    band = _mode_band(bins.f_hz, model.resonance_hz)
    resolution = resolution_hz(band, model.resonance_hz, model.damping_ratio)
    M = problem.measured(theta)[0]
    if rec is None or rec.n_records < 2:
        one = HeldOut("in-sample", 1, float("nan"), float("nan"), float("nan"))
        return one if rec is None else attenuations(one, rec, bins.f_hz, M[None, :], band, resolution, readings,
                                                    exported)
    J = _weighted_jacobian(problem.measured, theta, problem.sw)
    slack = _slack(problem, theta)
    active = np.flatnonzero(slack <= 1e-6 * max(1.0, problem.margin))
    if active.size:
        A = -_slack_jacobian(problem, theta)[active]
        _, s, vt = np.linalg.svd(A)
        rank = int(np.sum(s > 1e-9 * s[0])) if s.size else 0
        J = J @ vt[rank:].T  # the directions that keep the active constraints
    return prediction_scores(rec, bins.f_hz, fold_predictions(J, problem.sw, M, rec), band_hz=band,
                             resolution_hz=resolution, readings=readings, exported=exported)


def _as_exported(chain: Chain, model: ReducedModel, bins: Bins) -> np.ndarray | None:
    """Per bin, the response of the filter export writes at the log's rate over the model's as the fit
    compared it with the log: 1 where they are one (the Tustin form or the sampled chain, against a
    held force), the Tustin map's warp or the hold against a band-limited log's continuous response.
    None where export refuses the filter (it says why)."""
    f, fs = bins.f_hz, bins.fs_hz
    try:
        filt = chain.filter(model, fs, prewarp_hz=chain.default_prewarp_hz(model, fs, bins.intersample))
    except ParameterError:
        return None
    method = chain.filter_method if bins.intersample == "zoh" else "zoh"
    fitted = chain.response(model, f, fs, intersample=bins.intersample, sensor=False, method=method)
    return filter_response(filt.b, filt.a, f, fs) / fitted


def _sign_safe_covariance(problem: _SignSafeProblem, theta: np.ndarray) -> np.ndarray:
    """The sandwich of the unemphasised, unconstrained residual in log(m, f_r, zeta), lag 0: the
    constraint's misfit runs by design, not from the records' noise."""
    bins = problem.bins
    w = np.sqrt(bins.log_weight) / bins.floored_sigma
    J = _weighted_jacobian(problem.measured, theta, w)
    r = (problem.measured(theta)[0] - bins.response) * w
    return sandwich(J, np.concatenate([r.real, r.imag]), max(bins.n - 1.5, 1.0), lag=0)


def _cancellation_quality(bins: Bins, heldout: HeldOut, check: dict, min_attenuation: float, numbers: dict,
                          alternative=None, outside: str | None = None) -> Quality:
    """The cancellation verdict, the sign rule's violations counted around the mode."""
    coherence = median_coherence(bins.coherence)
    lo, hi = heldout.band_hz or bins.band_hz
    at_mode = int(np.sum(check["violating"] & (bins.f_hz >= lo) & (bins.f_hz <= hi)))
    numbers = {**numbers, "coherence_median": coherence, "sign_violations_at_mode": at_mode,
               "max_re_ratio_etfe": check["max_re_ratio"], "worse_reading": heldout.worse_reading}
    return cancellation_verdict(heldout=heldout, min_attenuation=min_attenuation, sign_violations=at_mode,
                                coherence=coherence, alternative=alternative, numbers=numbers, outside=outside)
