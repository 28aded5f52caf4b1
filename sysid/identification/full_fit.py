"""Fit of the full master model to an ETFE (paper Sec. 5, Fig. 7a), with the rig's measurement chain.

The six physical parameters p = exp(theta), positive by construction, and the chain: the table of
structures fitted on SEARCH_MAX_BINS log-spaced bins with the robust weights (a noisy structural
band is not traded for precise low bins), the chosen row refitted on every bin. The starts: the
high-frequency asymptote 1/(mm w^2), the structural peak and antiresonance of |G| w^2 and the
compliance 1/ku, through wa^2 = (km + ku)/mh, w1^2 w2^2 = km ku/(mm mh), w1^2 + w2^2 = wa^2 + km/mm.
"unsupported" when the data do not show two masses (:func:`_doubts`, :func:`_order_gain`), "good"
when held-out records are predicted within 5 % beyond their noise and the usable data reach down
to the hand's mode, else "poor".
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sysid.chain import Chain, Delay, DrivePole, DriveRolloff, SensorHighpass, SensorLowpass
from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.bins import MIN_FIT_BINS, Bins, relative_rms, usable_bins
from sysid.identification.fit import Context, Fit, Solve, Structure, fit_structure
from sysid.identification.heldout import HeldOut, held_out, systematic_scale
from sysid.identification.peaks import PEAK_PROMINENCE, find_peaks, log_grid
from sysid.identification.starts import DelayGrid
from sysid.identification.table import FittedChain, Table, TablePlan, fit_table, fitted_chain, rows
from sysid.identification.uncertainty import covariance, propagated_sd
from sysid.identification.verdicts import Quality, median_coherence, model_verdict
from sysid.models import FULL_PARAMETER_NAMES, FullModel

__all__ = ["MAX_SUPPORTED_NRMSE", "MIN_ORDER_GAIN", "SEARCH_MAX_BINS", "FullFit", "fit_full", "unsupported"]

# Relative rms misfit above which the two-mass structure is "unsupported": linear simulated devices
# give 0.01-0.05, friction and backlash 0.1-0.35 (the modes still right to 3 %).
MAX_SUPPORTED_NRMSE = 0.5
MIN_ORDER_GAIN = 3.0  # the two-mass model must cut the weighted squared error at least this much
SEARCH_MAX_BINS = 200  # the table compares structures on at most this many log-spaced bins
MIN_MODE_BINS = 5  # usable bins across the hand's half-power band, above an AC coupling, to resolve it


@dataclass(frozen=True)
class FullFit:
    """Result of :func:`fit_full`; :attr:`structure_supported` also when "poor" (as with friction or backlash)."""

    model: FullModel | None
    uncertainties: dict
    band_hz: tuple[float, float]
    nrmse: float
    supported: bool  # only when "good"
    message: str
    resonances_hz: tuple = ()
    damping_ratios: tuple = ()
    antiresonance_hz: float = float("nan")
    resonance_uncertainties_hz: tuple = ()
    quality: Quality | None = None
    fitted: FittedChain | None = None
    heldout: HeldOut | None = None
    fit: Fit | None = None

    @property
    def chain(self) -> Chain:
        return Chain() if self.fitted is None else self.fitted.chain

    @property
    def structure(self) -> str:
        return "full" if self.fitted is None else self.fitted.structure

    @property
    def verdict(self) -> str:
        if self.quality is not None:
            return self.quality.verdict
        return "good" if self.supported else "unsupported"

    @property
    def structure_supported(self) -> bool:
        return self.model is not None and self.verdict != "unsupported"


def unsupported(band_hz: tuple[float, float], message: str) -> FullFit:
    """A full model the data cannot carry, with the reason."""
    return FullFit(model=None, uncertainties={}, band_hz=band_hz, nrmse=float("nan"), supported=False,
                   message=message, quality=Quality("unsupported", message))


def fit_full(fr: FrequencyResponse, context: Context | None = None, *, band=None,
             delay: bool | None = None) -> FullFit:
    """Fit the six physical parameters of the full model and the rig's chain to ``fr`` (module docstring);
    ``band`` defaults to every usable bin, ``delay`` None fits a delay where the data show one.

    Examples
    --------
    A noise-free log of the bundled testbed (modes at 3.0 and 72.0 Hz):

    >>> from sysid.identification.etfe import etfe
    >>> from sysid.identification.excitation import SweepDesign, swept_sine
    >>> from sysid.identification.fit import Context
    >>> from sysid.identification.full_fit import fit_full
    >>> from sysid.simulated_rig import simulate_master
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> exc = swept_sine(SweepDesign())  # the paper's 3 s sweep at 5 kHz
    >>> x = simulate_master(DEFAULT_TESTBED.ideal(), exc.force_n, exc.sample_rate_hz)
    >>> full = fit_full(etfe(exc.force_n, x, exc.sample_rate_hz), Context(5000.0))
    >>> full.structure_supported, [round(f, 1) for f in full.resonances_hz]
    (True, [3.0, 72.0])
    """
    context = Context.of(fr) if context is None else context
    bins = Bins.of(fr, band, usable_bins(fr))
    features = _structural_features(bins, context)
    if features is None:
        lo, hi = bins.band_hz
        return unsupported(bins.band_hz, f"no structural resonance in {lo:.3g}-{hi:.3g} Hz: |G| w^2 shows no "
                                         "peak with an antiresonance below it, so the data do not support the "
                                         "two-mass model")
    chain_start = _chain_start(bins, context, features)
    plan = TablePlan(rows("full", context, delay=delay),
                     lambda row, subs, new: _feature_starts(features, row, chain_start, bins),
                     frozenset({Delay}) if delay is False else frozenset(), weights="robust", max_nfev=100)
    table = fit_table(bins.thinned(SEARCH_MAX_BINS), context, plan)
    final = table.chosen.fit.refit(bins, max_nfev=100)
    return _judged(final, table, features, delay)


@dataclass(frozen=True)
class _Features:

    structural_hz: float
    antiresonance_hz: float
    motor_mass: float
    compliance: float


def _structural_features(bins: Bins, context: Context) -> _Features | None:
    """Structural peak, antiresonance below it, mass and compliance (fixed factors divided out), or None."""
    f = bins.f_hz
    fixed = np.ones(f.size)
    for factor in context.fixed.factors:
        fixed = fixed * np.abs(factor.response(f))
    G = bins.smoothed / fixed
    H = np.abs(G) * (2 * np.pi * f) ** 2  # -> 1/mm above the modes
    grid, logH = log_grid(f, H)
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
            continue
        a = int(cand[np.argmin(logH[cand])])
        if logH[p] - logH[a] >= PEAK_PROMINENCE:
            best = (grid[p], grid[a])
            break
    if best is None:
        return None
    top = f >= max(2.0 * best[0], f[-1] / 1.5)
    if top.sum() < 3:
        top = f >= np.quantile(f, 0.8)
    return _Features(structural_hz=float(best[0]), antiresonance_hz=float(best[1]),
                     motor_mass=float(np.median(1.0 / H[top])), compliance=float(np.median(np.abs(G[f <= f[0] * 1.5]))))


def _full_from_features(mm, f_struct, f_anti, compliance, zeta_s, zeta_h) -> np.ndarray:
    w2, wa = 2 * np.pi * f_struct, 2 * np.pi * f_anti
    ku = 1.0 / compliance
    w1sq = 0.0
    for _ in range(50):
        km = mm * max(w1sq + w2**2 - wa**2, 0.05 * w2**2)
        mh = (km + ku) / wa**2
        w1sq = km * ku / (mm * mh * w2**2)
    mu = mm * mh / (mm + mh)
    return np.array([mm, mh, km, 2 * zeta_s * np.sqrt(km * mu), ku, 2 * zeta_h * np.sqrt(ku * (mm + mh))])


@dataclass(frozen=True)
class _ChainStart:
    """Delay [s], drive pole [Hz], high-pass corner [Hz]."""

    delay_s: float
    pole_hz: float
    highpass_hz: float


def _chain_start(bins: Bins, context: Context, features: _Features) -> _ChainStart:
    """The delay grid's delay and pole over 0.8-3 x the structural peak, the high-pass below the data."""
    f_s = features.structural_hz
    near = (bins.f_hz >= 0.8 * f_s) & (bins.f_hz <= 3 * f_s)
    pole_hz = 10 * bins.band_hz[1]
    tau = context.fixed.delay_s
    if near.sum() >= MIN_FIT_BINS:
        grid = DelayGrid(bins.subset(near, (float(bins.f_hz[near][0]), float(bins.f_hz[near][-1]))), context)
        starts = grid.reduced_starts(Structure.of("reduced", Delay), n_keep=1)
        if starts:
            tau = float(starts[0][3])
        with_pole = grid.reduced_starts(Structure.of("reduced", Delay, DrivePole), n_keep=1)
        if with_pole:
            pole_hz = float(np.exp(with_pole[0][4]))
    return _ChainStart(delay_s=tau, pole_hz=pole_hz, highpass_hz=float(bins.f_hz[0]) / 4)


def _feature_starts(features: _Features, structure: Structure, start: _ChainStart, bins: Bins) -> list:
    """The feature start for four damping guesses, with the chain's start values."""
    f_lo, f_hi = bins.band_hz
    values = {Delay: [start.delay_s], DrivePole: [start.pole_hz],
              DriveRolloff: [2 * features.structural_hz, np.sqrt(0.5)],
              SensorHighpass: [min(start.highpass_hz, f_lo)], SensorLowpass: [10 * f_hi]}
    chain = [x for spec in structure.specs
             for x in spec.kind.theta_of(np.array([values[spec.kind]]), np.array([np.nan]))[0]]
    return [np.array([*np.log(_full_from_features(features.motor_mass, features.structural_hz,
                                                  features.antiresonance_hz, features.compliance, zs, zh)), *chain])
            for zs in (0.02, 0.1) for zh in (0.2, 0.6)]


def _judged(fit: Fit, table: Table, features: _Features, delay: bool | None) -> FullFit:
    """The final fit with its uncertainties, held-out figures and verdict."""
    model = fit.plant
    assert isinstance(model, FullModel)
    heldout = held_out(fit)
    scale = systematic_scale(heldout)
    cov = covariance(fit) * scale**2
    sd_theta = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    params = model.vector()
    modes = model.modes()

    def mode_frequencies(theta):
        m = FullModel.from_vector(np.exp(theta[:6])).modes()
        return [x.frequency_hz for x in m] if len(m) == len(modes) else [np.nan] * len(modes)

    resonance_sd = propagated_sd(mode_frequencies, fit.theta, cov) if modes else np.zeros(0)
    bins = fit.bins
    result = FullFit(
        model=model, uncertainties={n: float(params[k] * sd_theta[k]) for k, n in enumerate(FULL_PARAMETER_NAMES)},
        band_hz=bins.band_hz, nrmse=relative_rms(fit.response(), bins.response, bins.magnitude, bins.log_weight),
        supported=True, message="fit supported by the data",
        resonances_hz=tuple(m.frequency_hz for m in modes), damping_ratios=tuple(m.damping_ratio for m in modes),
        antiresonance_hz=features.antiresonance_hz, resonance_uncertainties_hz=tuple(float(v) for v in resonance_sd),
        fitted=fitted_chain(fit, table, cov, delay), heldout=heldout, fit=fit)
    coherence = median_coherence(bins.coherence)
    doubts = _doubts(result, scale)
    gain = float("nan") if doubts else _order_gain(fit)  # the costly test only when the cheap ones pass
    if gain < MIN_ORDER_GAIN:
        doubts.append(f"a single mass-spring-damper explains the data almost as well (weighted error {gain:.2f}x "
                      f"the two-mass model's, below {MIN_ORDER_GAIN:g}x)")
    numbers = {"chi_rms": fit.chi_rms, "chi_median": fit.chi_median, "coherence_median": coherence,
               "n_bins": bins.n, "structure": fit.structure.label(), "order_gain": gain}
    if doubts:
        message = "; ".join(doubts)
        return replace(result, supported=False, message=message, quality=Quality("unsupported", message, numbers))
    assert result.heldout is not None and result.fitted is not None
    quality = model_verdict(what="full model", systematic=result.heldout.systematic, method=result.heldout.method,
                            coherence=coherence, alternative=result.fitted.alternative, numbers=numbers)
    hand = _hand_mode(result)
    quality = replace(quality, numbers={**quality.numbers, "hand_mode_resolved": hand.resolved,
                                        "hand_mode": hand.words})
    if hand.extrapolated and quality.verdict == "good":  # no usable bin reaches the mode: a guess
        quality = replace(quality, verdict="poor", reason=f"{hand.words}: the usable data lie above it, the "
                                                          "model's hand is an extrapolation")
    supported = quality.verdict == "good"
    return replace(result, supported=supported, quality=quality,
                   message="fit supported by the data" if supported else quality.reason)


@dataclass(frozen=True)
class _HandMode:
    """Whether the usable bins reach the hand's mode and resolve it, and words for what would."""

    extrapolated: bool
    resolved: bool
    words: str


def _hand_mode(full: FullFit) -> _HandMode:
    assert full.fit is not None
    f1, z1 = full.resonances_hz[0], full.damping_ratios[0]
    lo, hi = f1 * max(1.0 - z1, 0.1), f1 * (1.0 + z1)
    hp = full.chain.get(SensorHighpass)
    corner = 0.0 if hp is None else hp.hz
    f = full.fit.bins.f_hz
    n = int(np.sum((f >= max(lo, corner)) & (f <= hi)))
    resolved = n >= MIN_MODE_BINS and lo >= corner
    needs = [f"at least {MIN_MODE_BINS} usable bins in {lo:.3g}-{hi:.3g} Hz (bin spacing "
             f"{(hi - lo) / MIN_MODE_BINS:.3g} Hz or finer: records of {MIN_MODE_BINS / (hi - lo):.3g} s or longer, "
             f"excited down to {lo:.3g} Hz)"]
    if f[0] > lo:
        needs.append(f"the usable data start at {f[0]:.3g} Hz")
    if corner > lo:
        needs.append(f"a sensor AC-coupled below {lo:.3g} Hz (here {corner:.3g} Hz)")
    words = (f"the hand's mode ({f1:.3g} Hz, zeta {z1:.2f}) is {'' if resolved else 'not '}resolved by the data ({n} "
             f"usable bin(s) of its half-power band)" + ("" if resolved else "; it would need " + "; ".join(needs)))
    return _HandMode(extrapolated=bool(f[0] > f1), resolved=resolved, words=words)


def _doubts(fit: FullFit, scale: float = 1.0) -> list[str]:
    """Why the data do not support the two-mass model, the order test aside."""
    assert fit.model is not None
    lo, hi = fit.band_hz
    messages = []
    if len(fit.resonances_hz) < 2:
        messages.append("the fitted model has fewer than two resonant modes")
    elif not (lo <= fit.resonances_hz[-1] <= hi):
        messages.append(f"the fitted structural resonance {fit.resonances_hz[-1]:.4g} Hz lies outside the band")
    if fit.nrmse > MAX_SUPPORTED_NRMSE:
        messages.append(f"normalised error {fit.nrmse:.2f} exceeds {MAX_SUPPORTED_NRMSE}")
    params = fit.model.vector()
    with np.errstate(invalid="ignore", divide="ignore"):  # an undetermined parameter: inf / inf
        rel = np.array([fit.uncertainties[n] / scale / params[i] for i, n in enumerate(FULL_PARAMETER_NAMES)])
    if not np.all(np.isfinite(rel)) or rel[[0, 1, 2, 4]].max() > 0.5:
        messages.append("masses or stiffnesses are undetermined (relative uncertainty above 50 %)")
    return messages


def _order_gain(fit: Fit) -> float:
    """One mass-spring-damper's weighted squared error with the same chain, over the two-mass model's."""
    specs = tuple(s for s in fit.structure.specs if s.kind is not Delay)
    single = Structure("reduced", specs)
    single = single if fit.context.delay_known else single.plus(Delay)
    plant = fit.plant
    assert isinstance(plant, FullModel)
    chain_part = []
    full_slices = {s.kind: sl for s, sl in fit.structure.slices()}
    for spec, _ in single.slices():
        sl = full_slices.get(spec.kind)
        chain_part += list(fit.theta[sl]) if sl is not None else [max(fit.context.fixed.delay_s, 1e-9)]
    f_struct = np.sqrt(plant.transmission_stiffness / plant.motor_mass) / (2 * np.pi)
    starts = [np.array([np.log(1 / mass), np.log(f_r), np.log(zeta), *chain_part])
              for mass in (plant.motor_mass, plant.motor_mass + plant.handle_mass)
              for f_r in (fit.bins.band_hz[0] * 2, f_struct) for zeta in (0.03, 0.3)]
    try:
        one = fit_structure(fit.bins, single, fit.context, starts,
                            weights="robust+sigma" if fit.weights == "robust" else "sigma",
                            solve=Solve(max_nfev=100, max_starts=2))
    except FitError:
        return np.inf
    w = fit.bins.weight(fit.weights)
    return float(np.sum(np.abs((one.response() - fit.bins.response) * w) ** 2)) / max(fit.cost, 1e-300)
