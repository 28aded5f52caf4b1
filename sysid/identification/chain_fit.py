"""A master model fitted together with the measurement chain a real rig's log adds to it.

A rig's log does not see the device's Gf(s) alone. Between the logged force command and the logged
output lie a latency, a drive that turns the command into force through a pole, and a sensor that
may measure velocity or acceleration and be AC-coupled (:class:`sysid.models.MeasurementChain`).
What the position-normalised ETFE measures is therefore

    M(f) = Z{ e^{-s tau} P(s) D(s) S(s) s^n } / (j w)^n,

Z{.} the exact sampled response of the held command (the modified z-transform,
:func:`sysid.sampled.zoh_response`), P the reduced 1/(m s^2 + b s + k) or the full two-mass model,
D(s) = p/(s + p) the drive pole, S the sensor's high-pass (and low-pass), n = 0, 1, 2 for position, velocity or
acceleration (the ETFE divides by (j w)^n). For band-limited data (``intersample="bl"``) the
continuous e^{-s tau} P D S is used instead.

Which factors a fit carries is its :class:`Structure`. The bare reduced structure (no delay, no
pole) is compared in the form the cancellation runs as, the Tustin filter at the log's rate
(paper Sec. 6; :func:`sysid.identification.sampled_models.cancellation_filter`): a reduced chain with
a delay or a pole runs as the exact sampled chain, and its fit compares exactly that (for a
position output without high-pass, to rounding, the response of the exported filter).

The fit minimises chi^2 = sum_k |M_k - G_k|^2 / sigma_k^2 over the bins it is given, sigma_k the
ETFE's own 1-sigma error (no model-error floor: chi_rms = sqrt(chi^2 / (N - P/2)) is then ~1 when
the structure explains the data to their noise; every complex bin counts once and each of the P
real parameters absorbs half a bin), by ``scipy.optimize.least_squares`` over bounded parameters,
from starts made by :mod:`sysid.identification.delay_start`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.models import FullModel, MeasurementChain, ReducedModel
from sysid.sampled import tustin_s, zoh_response

__all__ = [
    "MAX_DELAY_S",
    "MAX_DELAY_SAMPLES",
    "OUTPUT_ORDER",
    "ChainData",
    "ChainFit",
    "Structure",
    "fit_structure",
]

OUTPUT_ORDER = {"position": 0, "velocity": 1, "acceleration": 2}


ROBUST_FALLBACK_CHI = 5.0  # fit_structure(robust_first=True): above this chi_rms the robust stage is kept


SIGMA_FLOOR = 1e-9  # of |G|: a numerical floor only (noise-free data), far below any measured error


MAX_DELAY_S = 5e-3  # the delay searched: 0 .. 5 ms, and at most MAX_DELAY_SAMPLES periods


MAX_DELAY_SAMPLES = 200


INACTIVE_POLE_FACTOR = 100.0  # a pole added to a fit starts this factor above the band (extended)


INACTIVE_LOWPASS_FACTOR = 10.0  # a sensor low-pass added to a fit starts this factor above the band


@dataclass(frozen=True)
class Structure:
    """Which factors of the measured chain a fit carries.

    Attributes
    ----------
    plant : {"reduced", "full"}
        1/(m s^2 + b s + k) with theta[:3] = log(1/m, f_r, zeta), or the six-parameter full model
        with theta[:6] = log(parameters).
    delay : bool
        A pure delay tau >= 0 [s] (theta entry in seconds, not logged).
    pole : bool
        A drive pole p [Hz] (theta entry log p).
    highpass : {0, 1, 2}
        The sensor's AC coupling: none, s/(s + h), or a 2nd-order Butterworth high-pass at h
        (theta entry log h).
    lowpass : {0, 1, 2}
        The sensor's roll-off: none, 1/(1 + s/l), or a 2nd-order Butterworth low-pass at l (theta
        entry log l, the last).
    """

    plant: str = "reduced"
    delay: bool = False
    pole: bool = False
    highpass: int = 0
    lowpass: int = 0

    @property
    def n_plant(self) -> int:
        return 3 if self.plant == "reduced" else 6

    @property
    def n_params(self) -> int:
        return self.n_plant + int(self.delay) + int(self.pole) + int(self.highpass > 0) + int(self.lowpass > 0)

    @property
    def bare(self) -> bool:
        """No chain factor at all."""
        return not (self.delay or self.pole or self.highpass or self.lowpass)

    def label(self) -> str:
        parts = [self.plant] + (["delay"] if self.delay else []) + (["pole"] if self.pole else [])
        if self.highpass:
            parts.append(f"highpass{self.highpass}")
        if self.lowpass:
            parts.append(f"lowpass{self.lowpass}")
        return "+".join(parts)

    def nests(self, bigger: Structure) -> bool:
        """``self`` is ``bigger`` with some of its factors removed."""
        if self.plant != bigger.plant or self.n_params >= bigger.n_params:
            return False
        if (self.delay and not bigger.delay) or (self.pole and not bigger.pole):
            return False
        if self.lowpass and self.lowpass != bigger.lowpass:
            return False
        return not self.highpass or self.highpass == bigger.highpass

    def split(self, theta) -> tuple[np.ndarray, float, float | None, float | None]:
        """theta -> (plant part, tau [s], drive pole [Hz] or None, high-pass corner [Hz] or None)."""
        theta = np.asarray(theta, dtype=float)
        i = self.n_plant
        tau, pole, hp = 0.0, None, None
        if self.delay:
            tau, i = float(theta[i]), i + 1
        if self.pole:
            pole, i = float(np.exp(theta[i])), i + 1
        if self.highpass:
            hp = float(np.exp(theta[i]))
        return theta[: self.n_plant], tau, pole, hp

    def lowpass_hz(self, theta) -> float | None:
        """The sensor low-pass corner [Hz] of theta (its last entry), None without a low-pass."""
        return float(np.exp(np.asarray(theta, dtype=float)[-1])) if self.lowpass else None

    def plant_model(self, theta) -> ReducedModel | FullModel:
        p = np.asarray(theta, dtype=float)[: self.n_plant]
        if self.plant == "reduced":
            g, f_r, zeta = np.exp(p)
            return ReducedModel.from_resonance(1.0 / g, f_r, zeta)
        return FullModel.from_vector(np.exp(p))

    @property
    def filter_method(self) -> str:
        """How a reduced model of this structure runs as the cancellation filter: "tustin" when bare
        (:func:`model_response` compares the Tustin filter with the data), else "zoh" (the exact
        sampled chain, also when its delay is fitted at zero)."""
        return "tustin" if self.bare else "zoh"

    def chain(self, theta) -> MeasurementChain:
        """The fitted :class:`MeasurementChain`."""
        _, tau, pole, hp = self.split(theta)
        return MeasurementChain(delay_s=float(tau), drive_pole_hz=pole, highpass_hz=hp,
                                highpass_order=self.highpass or 1, lowpass_hz=self.lowpass_hz(theta),
                                lowpass_order=self.lowpass or 2)


@dataclass(frozen=True)
class ChainData:
    """The ETFE bins one fit uses (arrays of equal length).

    Attributes
    ----------
    f_hz : (n,) float
    response : (n,) complex
        The unsmoothed position-normalised ETFE (``raw_response``) [m/N].
    sigma : (n,) float
        Its 1-sigma standard error.
    smoothed : (n,) complex
        The smoothed ETFE (for start values and peak tests).
    coherence : (n,) float
        NaN where undefined.
    fs_hz : float
    output_order : {0, 1, 2}
    intersample : {"zoh", "bl"}
    """

    f_hz: np.ndarray
    response: np.ndarray
    sigma: np.ndarray
    smoothed: np.ndarray
    coherence: np.ndarray
    fs_hz: float
    output_order: int = 0
    intersample: str = "zoh"

    @classmethod
    def from_response(cls, fr: FrequencyResponse, mask: np.ndarray | None = None) -> ChainData:
        sel = np.ones(fr.f_hz.size, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        # A noise-free (simulated) ETFE has sigma = 0; SIGMA_FLOOR of |G| keeps the weights finite.
        sigma = np.maximum(fr.uncertainty[sel], SIGMA_FLOOR * np.abs(fr.response[sel]))
        return cls(f_hz=fr.f_hz[sel], response=fr.raw_response[sel], sigma=sigma,
                   smoothed=fr.response[sel], coherence=fr.coherence[sel], fs_hz=fr.sample_rate_hz,
                   output_order=OUTPUT_ORDER[fr.output_kind], intersample=fr.intersample)

    def subset(self, mask) -> ChainData:
        m = np.asarray(mask)
        return replace(self, f_hz=self.f_hz[m], response=self.response[m], sigma=self.sigma[m],
                       smoothed=self.smoothed[m], coherence=self.coherence[m])

    def thinned(self, max_bins: int) -> ChainData:
        """At most ``max_bins`` bins, picked log-spaced (for the structure search, not the final fit)."""
        if self.f_hz.size <= max_bins:
            return self
        pick = np.unique(np.searchsorted(self.f_hz, np.geomspace(self.f_hz[0], self.f_hz[-1], max_bins)))
        return self.subset(np.clip(pick, 0, self.f_hz.size - 1))

    @property
    def band_hz(self) -> tuple[float, float]:
        return float(self.f_hz[0]), float(self.f_hz[-1])

    def weight(self, kind: str) -> np.ndarray:
        """Per-bin weights of the residual: "sigma", 1/sigma_k; "robust", sqrt(w_k) /
        sqrt(sigma_k^2 + (rho |G_k|)^2) with the log-frequency weights w_k and rho = 2 %
        (:mod:`sysid.identification.bins`)."""
        from sysid.identification.bins import MODEL_ERROR_FLOOR, log_weights

        if kind == "sigma":
            return 1.0 / self.sigma
        floor = MODEL_ERROR_FLOOR * np.abs(self.smoothed)
        return np.sqrt(log_weights(self.f_hz)) / np.sqrt(self.sigma**2 + floor**2)


def model_response(structure: Structure, theta, data: ChainData, f_hz=None) -> np.ndarray:
    """M(f) of the module docstring for ``structure`` at ``theta`` (default at the data's bins)."""
    f = data.f_hz if f_hz is None else np.asarray(f_hz, dtype=float)
    plant = structure.plant_model(theta)
    if structure.plant == "reduced" and structure.bare:
        assert isinstance(plant, ReducedModel)
        # the Tustin filter the bare model runs as (continuous for band-limited data)
        return plant.response(f) if data.intersample != "zoh" else plant.at(tustin_s(f, data.fs_hz))
    _, tau, pole, hp = structure.split(theta)
    chain = MeasurementChain(delay_s=max(tau, 0.0), drive_pole_hz=pole, highpass_hz=hp,
                             highpass_order=structure.highpass or 1, lowpass_hz=structure.lowpass_hz(theta),
                             lowpass_order=structure.lowpass or 2)
    num, den = chain.apply(*plant.tf(), sensor=True)
    if data.intersample != "zoh":
        s = 2j * np.pi * f
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * tau)
    return zoh_response(num, den, f, data.fs_hz, delay_s=max(tau, 0.0), output_order=data.output_order)


@dataclass(frozen=True)
class ChainFit:
    """One structure fitted to one set of bins (:func:`fit_structure`).

    ``chi2`` is sum |M - G|^2 / sigma^2 with the ETFE's sigma; ``weights`` names the weights of the
    solution ("sigma", or "robust": a 2 % floor and log-frequency weights, see
    :func:`fit_structure`).
    """

    structure: Structure
    theta: np.ndarray
    chi2: float
    data: ChainData = field(repr=False)
    nfev: int = 0
    weights: str = "sigma"

    @property
    def n_bins(self) -> int:
        return int(self.data.f_hz.size)

    @property
    def dof(self) -> float:
        return max(self.n_bins - 0.5 * self.structure.n_params, 1.0)

    @property
    def chi_rms(self) -> float:
        """sqrt(chi^2 / dof): ~1 when the model explains the data to the ETFE's noise."""
        return float(np.sqrt(self.chi2 / self.dof))

    @property
    def chi_median(self) -> float:
        """sqrt(median |r/sigma|^2 / ln 2): chi_rms's robust twin (|r/sigma|^2 of a complex Gaussian
        bin is exponential, median ln 2), blind to a few bins with errors that repeat in every trial."""
        return float(np.sqrt(np.median(np.abs(self.normalised_residual()) ** 2) / np.log(2.0)))

    def response(self, f_hz=None) -> np.ndarray:
        return model_response(self.structure, self.theta, self.data, f_hz)

    def normalised_residual(self) -> np.ndarray:
        return (self.response() - self.data.response) / self.data.sigma

    @property
    def cost(self) -> float:
        """sum |w_k (M_k - G_k)|^2 with the weights the solution was found with (``weights``)."""
        return float(np.sum(np.abs((self.response() - self.data.response) * self.data.weight(self.weights)) ** 2))

    @property
    def plant(self) -> ReducedModel | FullModel:
        return self.structure.plant_model(self.theta)

    @property
    def chain(self) -> MeasurementChain:
        return self.structure.chain(self.theta)

    @property
    def delay_s(self) -> float:
        return self.structure.split(self.theta)[1]


def bounds(structure: Structure, data: ChainData) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds of theta: the reduced mode between f_lo/20 and Nyquist, damping ratio 1e-3..5,
    the delay 0 .. min(5 ms, 200 periods), a pole between f_lo/4 and the larger of 2 fs and
    200 f_hi (a fast amplifier's pole lies above Nyquist), a high-pass corner between 0.05 Hz and
    f_hi, a low-pass corner between f_hi/20 (a roll-off inside the band's top decades: the full
    model's band reaches well above an anti-alias corner) and the larger of fs and
    2 INACTIVE_LOWPASS_FACTOR f_hi (an analog roll-off may lie above Nyquist; its start,
    INACTIVE_LOWPASS_FACTOR f_hi, stays inside)."""
    n = structure.n_params
    lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    f_lo, f_hi = data.band_hz
    if structure.plant == "reduced":
        lb[1], ub[1] = np.log(f_lo / 20), np.log(0.5 * data.fs_hz)
        lb[2], ub[2] = np.log(1e-3), np.log(5.0)
    i = structure.n_plant
    if structure.delay:
        lb[i], ub[i] = 0.0, max_delay_s(data.fs_hz)
        i += 1
    if structure.pole:
        lb[i], ub[i] = np.log(f_lo / 4), np.log(max(2.0 * data.fs_hz, 2 * INACTIVE_POLE_FACTOR * f_hi))
        i += 1
    if structure.highpass:
        lb[i], ub[i] = np.log(0.05), np.log(f_hi)
        i += 1
    if structure.lowpass:
        lb[i], ub[i] = np.log(f_hi / 20), np.log(max(data.fs_hz, 2 * INACTIVE_LOWPASS_FACTOR * f_hi))
    return lb, ub


def max_delay_s(fs_hz: float) -> float:
    return float(min(MAX_DELAY_S, MAX_DELAY_SAMPLES / fs_hz))


def fit_structure(data: ChainData, structure: Structure, starts, *, robust_first: bool = False,
                  max_nfev: int = 300, max_starts: int = 4, good_enough: float | None = 1.2) -> ChainFit:
    """Weighted complex least squares of ``structure`` from the best of ``starts``.

    Parameters
    ----------
    data : ChainData
    structure : Structure
    starts : sequence of array_like
        Start vectors theta; the first (e.g. a smaller nested fit, extended) is always polished,
        then the others in the order of their initial cost, at most ``max_starts`` in all, and
        none once the weighted rms residual of the best is below ``good_enough`` (1.2: within the
        noise; a laxer 3 stopped at a delay that had taken up a drive pole's lag, chi 2.7, where
        the next start found the pole, chi 1.0).
    robust_first : bool
        Solve first with a 2 % floor on sigma and log-frequency weights, then polish with pure
        sigma from there: on low-SNR two-mass data a pure-sigma fit from the feature start can
        trade the noisy structural band for the precise low-frequency bins. The polished solution
        is kept when its chi_rms is at most ROBUST_FALLBACK_CHI, else the robust one.
    max_nfev : int
        Evaluations for the first start (a third, at least 50, for the others).

    Returns
    -------
    ChainFit

    Raises
    ------
    FitError
        No start gave a finite solution.
    """
    from scipy.optimize import least_squares

    lb, ub = bounds(structure, data)
    inner = np.where(np.isfinite(ub - lb), 1e-9 * (ub - lb), 0.0)  # strictly inside, as TRF wants
    starts = [np.clip(np.asarray(t, dtype=float), lb + inner, ub - inner) for t in starts]
    if not starts:
        raise FitError(f"no start values for the {structure.label()} fit")

    def residual_fn(weight):
        def resid(theta):
            r = (model_response(structure, theta, data) - data.response) * weight
            return np.concatenate([r.real, r.imag])
        return resid

    pure = data.weight("sigma")
    first = residual_fn(data.weight("robust") if robust_first else pure)
    with np.errstate(all="ignore"):
        if len(starts) > max_starts:
            c0 = [float(np.sum(first(t) ** 2)) for t in starts]
            order = [0] + [i for i in np.argsort(c0) if i != 0]
            starts = [starts[i] for i in order[:max_starts]]
        best = None
        for k, theta0 in enumerate(starts):
            if best is not None and good_enough is not None:
                if 2 * best.cost / max(2 * data.f_hz.size - structure.n_params, 1) <= good_enough**2:
                    break
            try:
                sol = least_squares(first, theta0, bounds=(lb, ub), x_scale="jac", xtol=1e-10, ftol=1e-10,
                                    max_nfev=max_nfev if k == 0 else max(max_nfev // 3, 50))
            except (ValueError, np.linalg.LinAlgError):
                continue
            if np.isfinite(sol.cost) and (best is None or sol.cost < best.cost):
                best = sol
    if best is None:
        raise FitError(f"the {structure.label()} fit did not converge from any starting point")
    weights = "robust" if robust_first else "sigma"
    if robust_first:
        with np.errstate(all="ignore"):
            try:
                polished = least_squares(residual_fn(pure), best.x, bounds=(lb, ub), x_scale="jac", xtol=1e-10,
                                         ftol=1e-10, max_nfev=max_nfev)
            except (ValueError, np.linalg.LinAlgError):
                polished = None
        # The pure-sigma solution is the efficient one when the structure explains the data. When it
        # still misses them by far more than their noise (friction, backlash), the misfit and not the
        # noise decides, and the robust stage, which weighs the relative error evenly per decade, is
        # the better estimate (random devices with friction and backlash: worst mode error 2.1 %
        # robust, 3.6 % pure sigma).
        if polished is not None and np.isfinite(polished.cost):
            dof = max(data.f_hz.size - 0.5 * structure.n_params, 1.0)
            if 2 * polished.cost / dof <= ROBUST_FALLBACK_CHI**2:
                best, weights = polished, "sigma"
    theta = best.x
    chi2 = float(np.sum(np.abs((model_response(structure, theta, data) - data.response) / data.sigma) ** 2))
    return ChainFit(structure=structure, theta=theta, chi2=chi2, data=data, nfev=int(best.nfev), weights=weights)


def extended(fit: ChainFit, structure: Structure, *, pole_hz: float | None = None,
             lowpass_hz: float | None = None) -> np.ndarray:
    """A start for a larger nested ``structure`` from a smaller fit, its new factors nearly
    inactive: a pole p a hundred times above the band with the delay shortened by its
    low-frequency lag 1/(2 pi p) (a pole's phase is -w/p + O(w^3) and its magnitude
    1 - (w/p)^2/2, so the start's response is the fit's to 5e-5; a pole ten times above the band
    droops 0.5 % at its top, many sigma on precise data, and led the solver into a shorter
    delay's local minimum), a high-pass ten times below the band. ``pole_hz`` starts a new pole
    there instead (the delay shortened by its lag likewise). A new sensor low-pass starts at
    ``lowpass_hz`` (default INACTIVE_LOWPASS_FACTOR f_hi) with the delay shortened by its
    low-frequency lag, 1/(2 pi l) for order 1 and sqrt(2)/(2 pi l) for the Butterworth (whose
    magnitude then droops (f/l)^4/2, 5e-5 at the band's top at 10 f_hi; its phase error is
    O((f/l)^3), 5e-4 rad there)."""
    plant, tau, pole, hp = fit.structure.split(fit.theta)
    lp = fit.structure.lowpass_hz(fit.theta)
    f_lo, f_hi = fit.data.band_hz
    theta = list(plant)
    new_pole = structure.pole and pole is None
    p0 = pole if pole is not None else (pole_hz if pole_hz is not None else INACTIVE_POLE_FACTOR * f_hi)
    new_lowpass = structure.lowpass and lp is None
    l0 = lp if lp is not None else (lowpass_hz if lowpass_hz is not None else INACTIVE_LOWPASS_FACTOR * f_hi)
    if structure.delay:
        lag = 1.0 / (2 * np.pi * p0) if new_pole else 0.0
        if new_lowpass:
            lag += (np.sqrt(2.0) if structure.lowpass == 2 else 1.0) / (2 * np.pi * l0)
        theta.append(max(tau - lag, 0.0))
    if structure.pole:
        theta.append(np.log(p0))
    if structure.highpass:
        theta.append(np.log(hp if hp is not None else f_lo / 10))
    if structure.lowpass:
        theta.append(np.log(l0))
    return np.array(theta, dtype=float)


def f_statistic(small: ChainFit, big: ChainFit) -> float:
    """F of a nested pair: ((chi2_small - chi2_big) / (dp / 2)) / (chi2_big / dof_big), dp the extra
    real parameters (half a complex bin each, as in :attr:`ChainFit.dof`)."""
    dp = max(big.structure.n_params - small.structure.n_params, 1)
    return float(((small.chi2 - big.chi2) / (0.5 * dp)) / max(big.chi2 / big.dof, 1e-300))
