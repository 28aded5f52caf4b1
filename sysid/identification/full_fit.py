"""Fit of the full master model to an ETFE (paper Sec. 5, Fig. 7a), with the rig's measurement chain.

The reduced cancellation model (Fig. 7b, Eq. 7) is fitted in :mod:`sysid.identification.reduced_fit`;
both take their bins from :mod:`sysid.identification.bins` and the chain's structures from
:mod:`sysid.identification.chain_fit`.

Sampling convention. The log records position[k] = xm(kT) before force[k] acts and the force is
held over [kT, (k+1)T), so the ETFE of the device is the zero-order-hold discretisation of its
transfer function (with the chain: e^{-s tau} Gf D S sampled by the modified z-transform,
:func:`sysid.sampled.zoh_response`), not Gf(jw). Near 200 Hz at 5 kHz the two differ by about half
a sample of delay (7 deg), as much phase as the structural mode's damping gives it. The parameters
stay the continuous, physical ones; for band-limited data (``intersample == "bl"``) the
continuous response. The fit uses the unsmoothed trial mean ``raw_response``.

Full model (Fig. 7a): six parameters p = exp(theta), positive by construction, and the chain's
factors (:class:`sysid.identification.chain_fit.Structure`), fitted by complex least squares over
the usable bins (:func:`sysid.identification.bins.usable_bins`) in two stages: first with a 2 %
floor on the ETFE's sigma and log-frequency weights (robust against a noisy structural band being
traded for precise low-frequency bins), then with the ETFE's sigma alone, from there (so that
chi_rms measures the misfit against the noise). The start comes from features that cannot be
mistaken: the high-frequency asymptote 1/(mm w^2), the structural peak and the antiresonance of
|G| w^2, and the low-frequency compliance 1/ku, which fix mm, km, mh, ku through the exact
relations of the 4th-order model

    wa^2 = (km + ku)/mh,   w1^2 w2^2 = km ku/(mm mh),   w1^2 + w2^2 = wa^2 + km/mm,

and a few damping ratios are tried from there; the delay starts from the grid of
:mod:`sysid.identification.delay_start` on the structural band. The structures are tried in the
order bare, + delay, + drive pole (for velocity and acceleration outputs then + the sensor's AC
coupling of order 2 or 1, with and without the pole: a velocity sensor AC-coupled at 0.5 Hz behind
a 400 Hz drive pole needs all four factors, or the hand mode takes up the coupling's phase lead and
lands 7 % high) on at most 400 log-spaced bins, each larger one kept when the F test of
:mod:`sysid.identification.structure_search` supports it, and the chosen one is refitted on all
the bins. When none of these structures explains the data, the full model with a sensor low-pass
(an anti-alias roll-off, order 2) is tried as well (:func:`_lowpass_fits`), from starts whose
features see the ETFE with an assumed chain divided out, each also refitted without the low-pass
(:func:`_rescued`); they are kept only when the F test chooses one of them. When the data show
no peak with an antiresonance below it, the model is reported as unsupported rather than fitted.

Verdict (:mod:`sysid.identification.verdicts`): "unsupported" when the data do not show the two
masses (no structural feature, fewer than two fitted modes, the structural mode outside the band,
a parameter undetermined, or one mass-spring-damper with the same chain explaining the data almost
as well); else "good" when it explains the data within their uncertainty, "poor" when not. Only a
"good" model is ``supported``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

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
    usable_bins,
)
from sysid.identification.chain_fit import (
    OUTPUT_ORDER,
    ChainData,
    ChainFit,
    Structure,
    extended,
    fit_structure,
    model_response,
)
from sysid.identification.delay_start import reduced_starts
from sysid.identification.peaks import PEAK_PROMINENCE, find_peaks
from sysid.identification.structure_search import better, choose, f_statistic
from sysid.identification.uncertainty import covariance, propagated_sd
from sysid.identification.verdicts import CHI_GOOD, Quality, explains, median_coherence, structure_verdict
from sysid.models import FULL_PARAMETER_NAMES, FullModel, MeasurementChain

__all__ = ["MAX_SUPPORTED_NRMSE", "MIN_ORDER_GAIN", "FullFit", "fit_full"]

# Relative rms misfit above which the two-mass structure is "unsupported". Linear simulated devices
# give 0.01-0.05, friction and backlash 0.1-0.35 (the modes still right to 3 %); a wrong model
# order or a second unmodelled mode gives more.
MAX_SUPPORTED_NRMSE = 0.5


MIN_ORDER_GAIN = 3.0  # the two-mass model must cut the weighted squared error at least this much


LADDER_MAX_BINS = 400  # the structures are compared on at most this many log-spaced bins


@dataclass(frozen=True)
class FullFit:
    """Result of :func:`fit_full`.

    ``supported`` is True only for a "good" model (it explains the data within their
    uncertainty); :attr:`structure_supported` also for a "poor" one (the data show the two masses,
    but the fit misses them by more than their noise, e.g. friction and backlash).
    ``uncertainties`` are 1-sigma in the log's units, ``resonance_uncertainties_hz`` those of
    ``resonances_hz``; ``alternative`` names a structure that explains the data significantly
    better, with its F statistic (None when there is none).
    """

    model: FullModel | None
    uncertainties: dict
    band_hz: tuple[float, float]
    nrmse: float
    supported: bool
    message: str
    delay_s: float = 0.0
    delay_uncertainty_s: float | None = 0.0
    resonances_hz: tuple = ()
    damping_ratios: tuple = ()
    antiresonance_hz: float = float("nan")
    chain: MeasurementChain = field(default_factory=MeasurementChain)
    drive_pole_uncertainty_hz: float | None = None
    resonance_uncertainties_hz: tuple = ()
    quality: Quality | None = None
    structure: str = "full"
    alternative: tuple[str, float] | None = None
    delay_detected: bool = False

    @property
    def verdict(self) -> str:
        if self.quality is not None:
            return self.quality.verdict
        return "good" if self.supported else "unsupported"

    @property
    def structure_supported(self) -> bool:
        """The data show the two-mass structure (verdict "good" or "poor")."""
        return self.model is not None and self.verdict != "unsupported"

    def to_dict(self) -> dict | None:
        """MODEL.json's ``full`` section: None when the structure is unsupported (readers would use it)."""
        if not self.structure_supported:
            return None
        assert self.model is not None
        quality = {"nrmse": self.nrmse, "supported": bool(self.supported), "message": self.message}
        if self.quality is not None:
            quality.update(self.quality.to_dict())
        return {
            "parameters": self.model.parameters(),
            "uncertainties": self.uncertainties,
            "resonances_hz": list(self.resonances_hz),
            "resonance_uncertainties_hz": list(self.resonance_uncertainties_hz),
            "damping_ratios": list(self.damping_ratios),
            "band_hz": list(self.band_hz),
            "structure": self.structure,
            **self.chain.to_dict(delay_uncertainty_s=self.delay_uncertainty_s,
                                 drive_pole_uncertainty_hz=self.drive_pole_uncertainty_hz),
            "delay_detected": self.delay_detected,
            "quality": quality,
        }

    def verdict_dict(self, *, with_rejected_fit: bool = True) -> dict:
        """MODEL.json's ``full_verdict``: the verdict and why, with a rejected fit for the record."""
        reason = self.quality.reason if self.quality is not None else self.message
        d: dict = {"verdict": self.verdict, "reason": reason, "supported": bool(self.supported),
                   "message": self.message}
        if with_rejected_fit and self.model is not None and not self.structure_supported:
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




def fit_full(fr: FrequencyResponse, *, band=None, delay: bool | None = None) -> FullFit:
    """Fit the six physical parameters of the full model and the rig's chain to ``fr`` (module docstring).

    Parameters
    ----------
    fr : FrequencyResponse
    band : (lo_hz, hi_hz), optional
        Fit band; default the usable bins (:func:`sysid.identification.bins.usable_bins`).
    delay : bool or None
        None: a pure delay (measurement latency) is added when the data support it; True: always;
        False: never (a better structure with a delay is then named by the verdict).

    Returns
    -------
    FullFit
        ``model=None`` with the reason when the data show no structural resonance; otherwise the
        fit with its verdict (``quality``).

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
    >>> full.structure_supported, [round(f, 1) for f in full.resonances_hz]
    (True, [3.0, 72.0])
    """
    usable = usable_bins(fr)
    bins = fit_bins(fr, _default_band(fr, usable) if band is None else band, usable)
    features = _structural_features(bins)
    if features is None:
        lo, hi = bins.band_hz
        message = (f"no structural resonance in {lo:.3g}-{hi:.3g} Hz: |G| w^2 shows no peak "
                   "with an antiresonance below it, so the data do not support the two-mass model")
        return FullFit(model=None, uncertainties={}, band_hz=bins.band_hz, nrmse=float("nan"), supported=False,
                       message=message, quality=Quality("unsupported", message))
    in_band = usable & (fr.f_hz >= bins.band_hz[0]) & (fr.f_hz <= bins.band_hz[1])
    data = ChainData.from_response(fr, in_band)
    thinned = data.thinned(LADDER_MAX_BINS)
    highpass = OUTPUT_ORDER[fr.output_kind] > 0
    chosen, fits = _ladder(thinned, features, delay, highpass=highpass)
    if delay is not False and not any(explains(f.chi_rms, f.chi_median) for f, ok in fits if ok):
        rescued = _rescued(fits, _lowpass_fits(thinned, bins, features, fits, highpass=highpass))
        best = _choose(rescued)
        if all(best is not f for f, _ in fits):  # else the fit stays as it was, its record too
            chosen, fits = best, rescued
    final = chosen if chosen.n_bins == data.f_hz.size else _polished(chosen, data)
    return _judged(final, chosen, fits, bins, features, delay)


def _polished(fit: ChainFit, data: ChainData) -> ChainFit:
    """The structure the ladder chose, refitted on all the band's bins from its solution."""
    try:
        return fit_structure(data, fit.structure, [fit.theta], robust_first=fit.weights == "robust", max_starts=1,
                             good_enough=None, max_nfev=200)
    except FitError:
        return replace(fit, data=data, chi2=float(np.sum(np.abs(
            (model_response(fit.structure, fit.theta, data) - data.response) / data.sigma) ** 2)))


def _default_band(fr: FrequencyResponse, usable: np.ndarray) -> tuple[float, float]:
    f_ok = fr.f_hz[usable]
    if f_ok.size < MIN_FIT_BINS:
        raise FitError(f"only {f_ok.size} usable bins in the ETFE (at least {MIN_FIT_BINS} needed); "
                       f"{NO_DATA_HINT}")
    return float(f_ok[0]), float(f_ok[-1])


def _ladder(data: ChainData, features: _Features, delay: bool | None, *,
            highpass: bool) -> tuple[ChainFit, list[tuple[ChainFit, bool]]]:
    """Fit the full structures in order and choose one (module docstring): (chosen, [(fit, eligible)])."""
    rungs: list[tuple[Structure, bool]] = []
    if delay is not True:
        rungs.append((Structure("full"), True))
    if delay is False:
        rungs += [(Structure("full", pole=True), True), (Structure("full", delay=True), False)]
    else:
        rungs += [(Structure("full", delay=True), True), (Structure("full", delay=True, pole=True), True)]
        if highpass:
            rungs += [(Structure("full", delay=True, highpass=2), True),
                      (Structure("full", delay=True, highpass=1), True),
                      (Structure("full", delay=True, pole=True, highpass=1), True),
                      (Structure("full", delay=True, pole=True, highpass=2), True)]
    start = _chain_start(data, features)
    fits: list[tuple[ChainFit, bool]] = []
    for structure, eligible in rungs:
        done = [f for f, ok in fits if ok]
        if eligible and len(done) >= 2 and min(f.chi_rms for f in done) <= CHI_GOOD:
            continue
        nested = sorted((f for f, _ in fits if f.structure.nests(structure)), key=lambda f: f.chi2)[:1]
        starts = [extended(f, structure) for f in nested] + _feature_starts(features, structure, start, data)
        try:
            fits.append((fit_structure(data, structure, starts, robust_first=True, max_starts=2, good_enough=None,
                                       max_nfev=200), eligible))
        except FitError:
            continue
    return _choose(fits), fits


def _choose(fits: list[tuple[ChainFit, bool]]) -> ChainFit:
    """:func:`sysid.identification.structure_search.choose` over the ladder's (fit, eligible) pairs."""
    chosen = choose([f for f, _ in fits], [ok for _, ok in fits])
    if chosen is None:
        raise FitError(f"the full-model fit did not converge from any starting point; {NO_CONVERGENCE_HINT}")
    return chosen


def _rescued(fits: list[tuple[ChainFit, bool]], lowpass: list[ChainFit]) -> list[tuple[ChainFit, bool]]:
    """The ladder's ``fits`` with the low-pass fits added, and each low-pass fit's structure
    without the low-pass refitted from its solution (the delay lengthened by the low-pass's lag):
    the low-pass starts can find a basin the ladder's starts missed, also for a sensor without a
    roll-off (its corner then runs to the upper bound), and the F test must see that basin without
    the low-pass too. A refit replaces the ladder's fit of its structure when its chi2 is lower."""
    out = list(fits)
    for fit in lowpass:
        out.append((fit, True))
        s = fit.structure
        bare = Structure(s.plant, delay=s.delay, pole=s.pole, highpass=s.highpass)
        theta = np.array(fit.theta[:-1], dtype=float)
        lp = s.lowpass_hz(fit.theta)
        assert lp is not None
        theta[bare.n_plant] += np.sqrt(2.0) / (2 * np.pi * lp)  # the delay entry (every rung has one)
        try:
            refit = fit_structure(fit.data, bare, [theta], robust_first=fit.weights == "robust", max_starts=1,
                                  good_enough=None, max_nfev=200)
        except FitError:
            continue
        same = [i for i, (f, _) in enumerate(out) if f.structure == bare]
        if not same:
            out.append((refit, True))
        elif refit.chi2 < out[same[0]][0].chi2:
            out[same[0]] = (refit, out[same[0]][1])
    return out


LOWPASS_GRID = ((8.0, 4.0), (4.0, 4.0), (8.0, 8.0), (4.0, 8.0))  # (f_s / high-pass, low-pass / f_s) starts


def _lowpass_fits(data: ChainData, bins: FitBins, features: _Features, fits: list[tuple[ChainFit, bool]], *,
                  highpass: bool) -> list[ChainFit]:
    """The full model with delay, drive pole, the sensor's high-pass (when it may have one) and a
    2nd-order sensor low-pass, tried when the ladder's structures all miss the data (module docstring).

    A roll-off near the structural mode and a 2nd-order AC coupling near the hand mode bend |G| w^2
    at both ends, so the features' motor mass and compliance are wrong by orders of magnitude (25 kg
    for 0.12 kg behind a 300 Hz roll-off). The starts therefore take the features of the ETFE with
    an assumed chain divided out: the drive pole of :func:`_chain_start`, high-pass corners at f_s/8
    and f_s/4 and low-pass corners at 4 f_s and 8 f_s (f_s the structural peak), besides the best
    nested fit with the low-pass ten times above the band.
    """
    start = _chain_start(data, features)
    s = 2j * np.pi * bins.f_hz
    out = []
    for order in ((2, 1) if highpass else (0,)):
        structure = Structure("full", delay=True, pole=True, highpass=order, lowpass=2)
        nested = sorted((f for f, _ in fits if f.structure.nests(structure)), key=lambda f: f.chi2)[:1]
        starts = [extended(f, structure) for f in nested]
        for hp_ratio, lp_ratio in LOWPASS_GRID:
            hp_hz = features.structural_hz / hp_ratio if order else None
            lp_hz = features.structural_hz * lp_ratio
            chain = MeasurementChain(drive_pole_hz=start.pole_hz, highpass_hz=hp_hz, highpass_order=order or 1,
                                     lowpass_hz=lp_hz, lowpass_order=2)
            num, den = chain.apply([1.0], [1.0])
            seen = _structural_features(replace(bins, smoothed=bins.smoothed * np.polyval(den, s) / np.polyval(num, s)))
            if seen is None:
                continue
            # the grid's delay took up the lags of the pole and the low-pass assumed here
            lag = 1.0 / (2 * np.pi * start.pole_hz) + np.sqrt(2.0) / (2 * np.pi * lp_hz)
            assumed = replace(start, delay_s=max(start.delay_s - lag, 0.0),
                              highpass_hz=hp_hz if hp_hz is not None else start.highpass_hz)
            starts += [np.r_[theta, np.log(lp_hz)] for theta in _feature_starts(seen, structure, assumed, data)]
        try:
            out.append(fit_structure(data, structure, starts, robust_first=True, max_starts=3, good_enough=None,
                                     max_nfev=200))
        except FitError:
            continue
    return out


@dataclass(frozen=True)
class _ChainStart:
    """The chain's start values: delay [s], drive pole [Hz], high-pass corner [Hz]."""

    delay_s: float
    pole_hz: float
    highpass_hz: float


def _chain_start(data: ChainData, features: _Features) -> _ChainStart:
    """The delay and pole of the best delay-grid start of a reduced chain over 0.8-3 x the
    structural peak (one mode dominates there), the high-pass a quarter of the lowest bin."""
    f_s = features.structural_hz
    near = (data.f_hz >= 0.8 * f_s) & (data.f_hz <= 3 * f_s)
    pole_hz = 10 * data.band_hz[1]
    tau = 0.0
    if near.sum() >= MIN_FIT_BINS:
        band = data.subset(near)
        starts = reduced_starts(band, Structure(delay=True), n_keep=1)
        if starts:
            tau = float(starts[0][3])
        with_pole = reduced_starts(band, Structure(delay=True, pole=True), n_keep=1)
        if with_pole:
            pole_hz = float(np.exp(with_pole[0][4]))
    return _ChainStart(delay_s=tau, pole_hz=pole_hz, highpass_hz=data.f_hz[0] / 4)


def _feature_starts(features: _Features, structure: Structure, start: _ChainStart, data: ChainData) -> list:
    """The feature start (module docstring) for four damping guesses, with the chain's start values."""
    out = []
    for zs in (0.02, 0.1):
        for zh in (0.2, 0.6):
            theta = list(np.log(_full_from_features(features.motor_mass, features.structural_hz,
                                                    features.antiresonance_hz, features.compliance, zs, zh)))
            if structure.delay:
                theta.append(start.delay_s)
            if structure.pole:
                theta.append(np.log(start.pole_hz))
            if structure.highpass:
                theta.append(np.log(start.highpass_hz))
            out.append(np.array(theta))
    return out


def _judged(fit: ChainFit, chosen: ChainFit, fits: list[tuple[ChainFit, bool]], bins: FitBins,
            features: _Features, delay: bool | None) -> FullFit:
    """The final fit with its uncertainties and verdict (module docstring); ``chosen`` is the same
    structure on the ladder's bins, against which the other ``fits`` are compared."""
    model = fit.plant
    assert isinstance(model, FullModel)
    chain = fit.chain
    cov = covariance(fit)
    params = model.vector()
    sd_theta = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    modes = model.modes()
    n_modes = len(modes)

    def mode_frequencies(theta):
        m = FullModel.from_vector(np.exp(theta[:6])).modes()
        return [x.frequency_hz for x in m] if len(m) == n_modes else [np.nan] * n_modes

    resonance_sd = propagated_sd(mode_frequencies, fit.theta, cov) if n_modes else np.zeros(0)
    Gm = model_response(fit.structure, fit.theta, fit.data, bins.f_hz)
    i = 6
    delay_sd = pole_sd = None
    if fit.structure.delay:
        delay_sd, i = float(sd_theta[i]), i + 1
    if fit.structure.pole:
        pole_sd = float(np.exp(fit.theta[i]) * sd_theta[i])
    alternative = None
    for other, _ in fits:
        if other is not chosen and better(other, chosen):
            F = f_statistic(chosen, other)
            if alternative is None or F > alternative[1]:
                alternative = (other.structure.label(), F)
    coherence = median_coherence(fit.data.coherence)
    result = FullFit(
        model=model, uncertainties={n: float(params[k] * sd_theta[k]) for k, n in enumerate(FULL_PARAMETER_NAMES)},
        band_hz=bins.band_hz, nrmse=relative_rms(Gm, bins.response, bins.magnitude, bins.log_weight),
        supported=True, message="fit supported by the data", delay_s=chain.delay_s, delay_uncertainty_s=delay_sd,
        resonances_hz=tuple(m.frequency_hz for m in modes), damping_ratios=tuple(m.damping_ratio for m in modes),
        antiresonance_hz=features.antiresonance_hz, chain=chain, drive_pole_uncertainty_hz=pole_sd,
        resonance_uncertainties_hz=tuple(float(v) for v in resonance_sd), structure=fit.structure.label(),
        alternative=alternative,
        delay_detected=bool(fit.structure.delay and delay is None and delay_sd is not None
                            and chain.delay_s > 3 * delay_sd),
    )
    numbers = {"chi_rms": fit.chi_rms, "chi_median": fit.chi_median, "coherence_median": coherence,
               "n_bins": fit.n_bins, "structure": fit.structure.label(),
               "alternative": None if alternative is None else {"structure": alternative[0],
                                                                "f_statistic": alternative[1]},
               "f_statistics": {o.structure.label(): _f_between(chosen, o) for o, _ in fits if o is not chosen}}
    gain = _order_gain(fit)
    numbers["order_gain"] = gain
    doubts = _doubts(result, gain)
    if doubts:
        message = "; ".join(doubts)
        return replace(result, supported=False, message=message, quality=Quality("unsupported", message, numbers))
    quality = structure_verdict(what="full model", chi_rms=fit.chi_rms, chi_median=fit.chi_median,
                                coherence=coherence, alternative=alternative, numbers=numbers)
    supported = quality.verdict == "good"
    return replace(result, supported=supported, quality=quality,
                   message="fit supported by the data" if supported else quality.reason)


def _f_between(a: ChainFit, b: ChainFit) -> float:
    small, big = (a, b) if a.structure.n_params <= b.structure.n_params else (b, a)
    return f_statistic(small, big)


def _doubts(fit: FullFit, gain: float) -> list[str]:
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
    if gain < MIN_ORDER_GAIN:
        messages.append(
            f"a single mass-spring-damper explains the data almost as well (weighted error {gain:.2f}x the "
            f"two-mass model's, below {MIN_ORDER_GAIN:g}x)"
        )
    return messages


def _order_gain(fit: ChainFit) -> float:
    """The weighted squared error of one mass-spring-damper with the same chain factors over the
    same bins, over the two-mass model's (the weights the two-mass solution was found with): the
    second mode must explain clearly more (MIN_ORDER_GAIN), else it is not in the data (e.g. a
    one-mode device whose low-frequency noise the extra mode absorbs)."""
    single = _single_mode(fit)
    if single is None:
        return np.inf
    w = fit.data.weight(fit.weights)
    cost = float(np.sum(np.abs((single.response() - fit.data.response) * w) ** 2))
    return cost / max(fit.cost, 1e-300)


def _single_mode(fit: ChainFit) -> ChainFit | None:
    """One mode with the full fit's chain factors, fitted as the full fit was (same weights)."""
    s = fit.structure
    # a bare full model is compared with the ZOH-sampled single mode (not the Tustin filter)
    single = Structure("reduced", delay=True, pole=s.pole, highpass=s.highpass, lowpass=s.lowpass)
    _, tau, pole, hp = s.split(fit.theta)
    lp = s.lowpass_hz(fit.theta)
    plant = fit.plant
    assert isinstance(plant, FullModel)
    starts = []
    for mass in (plant.motor_mass, plant.motor_mass + plant.handle_mass):
        for f_r in (fit.data.band_hz[0] * 2, np.sqrt(plant.transmission_stiffness / plant.motor_mass) / (2 * np.pi)):
            for zeta in (0.03, 0.3):
                theta = [np.log(1 / mass), np.log(f_r), np.log(zeta), max(tau, 1e-9)]
                theta += ([np.log(pole)] if pole else []) + ([np.log(hp)] if hp else []) + ([np.log(lp)] if lp else [])
                starts.append(np.array(theta))
    try:
        return fit_structure(fit.data, single, starts, robust_first=fit.weights == "robust", max_starts=2,
                             good_enough=None, max_nfev=150)
    except FitError:
        return None
