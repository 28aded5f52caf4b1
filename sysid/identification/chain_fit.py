"""A master model fitted together with the measurement chain a real rig's log adds to it.

A rig's log does not see the device's Gf(s) alone (:class:`sysid.models.MeasurementChain`). What the
position-normalised ETFE measures is

    M(f) = Z{ g e^{-s (tau + tau_s)} P(s) D(s) R(s) S(s) L(s) s^n } / (j w)^n,

Z{.} the exact sampled response of the held command (the modified z-transform,
:func:`sysid.sampled.modified_z_from_poles`), P the reduced model (Eq. 7, with or without its
antiresonance factor) or the full two-mass model, D the drive's pole and R its roll-off, S and L the
sensor's high-pass and low-pass, g the sensor's gain and polarity, n = 0, 1, 2 for position,
velocity or acceleration. For band-limited data (``intersample="bl"``) the continuous response.

Which factors a fit carries is its :class:`Structure`; what is known and held fixed (the log's
sampling, the chain's polarity, the factors the user declared with ``teleid fit --sensor`` and
``--delay-ms``) is its :class:`Context`. Every factor has its parameters, its bounds and its place
in the chain in one table, :data:`FACTORS`. A fitted sensor filter stays outside the band it is
fitted over (a high-pass corner below it, a low-pass corner above it): a sensor filter inside the
band is not a sensor, it is the fit explaining the device away; an undeclared roll-off inside the
band is the device's (R), which the filter then carries.

The bare reduced structure (no factor, nothing declared) is compared in the form the cancellation
runs as, the Tustin filter at the log's rate (paper Sec. 6); every other reduced structure runs
as the exact sampled chain, and its fit compares exactly that.

The fit minimises sum_k |w_k (M_k - G_k)|^2 over the bins it is given (w_k = 1/sigma_k, or the
robust weights of :meth:`ChainData.weight`) by Levenberg-Marquardt over bounded parameters
(:func:`sysid.identification.least_squares.levenberg_marquardt`), its Jacobian by forward
differences evaluated in one batched call.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from sysid.checks import check_choice
from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse, RecordSpectra
from sysid.identification.least_squares import Solution, levenberg_marquardt
from sysid.models import Antiresonance, FullModel, MeasurementChain, ReducedModel
from sysid.sampled import FactoredNumerator, modified_z_from_poles, tustin_s

__all__ = [
    "FACTORS",
    "MAX_DELAY_S",
    "MAX_DELAY_SAMPLES",
    "OUTPUT_ORDER",
    "ChainData",
    "ChainFit",
    "Context",
    "Structure",
    "at_bound",
    "bounds",
    "by_initial_cost",
    "fit_structure",
    "leak_start",
    "max_delay_s",
    "responses",
]

OUTPUT_ORDER = {"position": 0, "velocity": 1, "acceleration": 2}


SIGMA_FLOOR = 1e-9  # of |G|: a numerical floor only (noise-free data), far below any measured error


MAX_DELAY_S = 5e-3  # the delay searched: 0 .. 5 ms, and at most MAX_DELAY_SAMPLES periods


MAX_DELAY_SAMPLES = 200


ROBUST_FALLBACK_CHI = 5.0  # fit_structure(weights="robust+sigma"): above this chi_rms the robust stage is kept


LEAK_FACTOR = 10.0  # the antiresonance factor's leak lies this factor below the band


ANTIRESONANCE_RATIO = (0.05, 0.95)  # the antiresonance's bounds, times the mode's frequency


LEAK_RATIO = (0.01, 0.9)  # the leak's bounds, times the antiresonance's frequency (the hand's mode lies below it)


# The chain's factors: name -> (parameters in theta, where it belongs). "device": the cancellation
# filter carries it; "sensor": the identification's sensor, never in the filter; "model": the
# filter's own class.
FACTORS = {
    "antiresonance": (("log antiresonance_ratio", "log antiresonance_damping", "log leak_ratio"), "model"),
    "delay": (("delay_s",), "device"),
    "pole": (("log drive_pole_hz",), "device"),
    "rolloff": (("log drive_rolloff_hz", "log drive_rolloff_damping"), "device"),
    "highpass": (("log highpass_hz",), "sensor"),
    "lowpass": (("log lowpass_hz",), "sensor"),
}


@dataclass(frozen=True)
class Structure:
    """Which factors of the measured chain a fit carries (theta in the order of :data:`FACTORS`).

    Attributes
    ----------
    plant : {"reduced", "full"}
        1/(m s^2 + b s + k) with theta[:3] = log(1/m, f_r, zeta), or the six-parameter full model
        with theta[:6] = log(parameters).
    antiresonance : bool
        The reduced model's antiresonance factor (:class:`sysid.models.ReducedModel`).
    delay, pole, rolloff : bool
        The device's delay, drive pole and second-order roll-off.
    highpass, lowpass : {0, 1, 2}
        The sensor's high-pass and low-pass, of order 1 or 2 (0: none).
    """

    plant: str = "reduced"
    antiresonance: bool = False
    delay: bool = False
    pole: bool = False
    rolloff: bool = False
    highpass: int = 0
    lowpass: int = 0

    @property
    def n_plant(self) -> int:
        return 3 if self.plant == "reduced" else 6

    def factors(self) -> tuple[str, ...]:
        """The factors present, in theta's order."""
        return tuple(name for name in FACTORS if getattr(self, name))

    def index(self) -> dict[str, int]:
        """name -> the position of the factor's first parameter in theta."""
        out, i = {}, self.n_plant
        for name in self.factors():
            out[name] = i
            i += len(FACTORS[name][0])
        return out

    @property
    def n_params(self) -> int:
        return self.n_plant + sum(len(FACTORS[name][0]) for name in self.factors())

    @property
    def bare(self) -> bool:
        """No factor at all."""
        return not self.factors()

    def label(self) -> str:
        parts = [self.plant]
        for name in self.factors():
            order = getattr(self, name)
            parts.append(f"{name}{order}" if name in ("highpass", "lowpass") else name)
        return "+".join(parts)

    def plus(self, name: str, order: int = 1) -> Structure:
        """This structure with the factor ``name`` (of ``order`` for a sensor filter)."""
        return self._with(name, order)

    def minus(self, name: str) -> Structure:
        """This structure without the factor ``name``."""
        return self._with(name, 0)

    def _with(self, name: str, order: int) -> Structure:
        values = {f: getattr(self, f) for f in ("antiresonance", "delay", "pole", "rolloff", "highpass", "lowpass")}
        if name not in values:
            raise ValueError(f"no factor {name!r}")
        values[name] = order if name in ("highpass", "lowpass") else bool(order)
        return Structure(self.plant, bool(values["antiresonance"]), bool(values["delay"]), bool(values["pole"]),
                         bool(values["rolloff"]), int(values["highpass"]), int(values["lowpass"]))

    def plant_model(self, theta, context: Context | None = None) -> ReducedModel | FullModel:
        p = np.asarray(theta, dtype=float)
        if self.plant == "full":
            return FullModel.from_vector(np.exp(p[:6]))
        g, f_r, zeta = np.exp(p[:3])
        zeros = None
        if self.antiresonance:
            i = self.index()["antiresonance"]
            if context is None or context.leak_hz is None:
                raise ValueError("an antiresonance factor needs the context's leak_hz")
            f_z = float(f_r * np.exp(p[i]))
            zeros = Antiresonance(f_z, float(np.exp(p[i + 1])), f_z * float(np.exp(p[i + 2])))
        return ReducedModel.from_resonance(1.0 / g, f_r, zeta, zeros)

    def chain(self, theta, context: Context) -> MeasurementChain:
        """The :class:`MeasurementChain` of ``theta``: the fitted factors with the context's fixed ones."""
        p, idx = np.asarray(theta, dtype=float), self.index()
        fixed = context.sensor
        chain = replace(fixed, delay_s=float(p[idx["delay"]]) if self.delay else context.delay_s,
                        polarity=context.polarity)
        if self.pole:
            chain = replace(chain, drive_pole_hz=float(np.exp(p[idx["pole"]])))
        if self.rolloff:
            i = idx["rolloff"]
            chain = replace(chain, drive_rolloff_hz=float(np.exp(p[i])), drive_rolloff_damping=float(np.exp(p[i + 1])))
        if self.highpass:
            chain = replace(chain, highpass_hz=float(np.exp(p[idx["highpass"]])), highpass_order=self.highpass)
        if self.lowpass:
            chain = replace(chain, lowpass_hz=float(np.exp(p[idx["lowpass"]])), lowpass_order=self.lowpass)
        return chain

    def filter_method(self, context: Context) -> str:
        """How a reduced model of this structure runs as the cancellation filter: "tustin" when it and
        the context carry nothing (the model is then compared as its Tustin filter), else "zoh" (the
        exact sampled chain, also when a delay is fitted at zero)."""
        return "tustin" if self.bare and context.bare and self.plant == "reduced" else "zoh"


@dataclass(frozen=True)
class Context:
    """What a fit holds fixed.

    Attributes
    ----------
    fs_hz : float
        The log's sample rate [Hz].
    output_order : {0, 1, 2}
        Position, velocity or acceleration output.
    intersample : {"zoh", "bl"}
    polarity : {1, -1}
        The chain's sign (found from the data, or declared).
    polarity_known : bool
        ``polarity`` is declared: the fits do not question it.
    sensor : MeasurementChain
        The sensor's declared factors: gain, latency, high-pass, low-pass (the device's fields unused).
    delay_s : float
        The device's delay when the structure does not fit one: 0, or the one ``--delay-ms`` fixes.
    delay_known : bool
        ``delay_s`` is known (declared): no structure fits a delay.
    leak_hz : float or None
        Where an antiresonance factor's leak starts (LEAK_FACTOR below the band; the fit moves it).
    """

    fs_hz: float
    output_order: int = 0
    intersample: str = "zoh"
    polarity: int = 1
    polarity_known: bool = False
    sensor: MeasurementChain = field(default_factory=MeasurementChain)
    delay_s: float = 0.0
    delay_known: bool = False
    leak_hz: float | None = None

    @classmethod
    def of(cls, fr: FrequencyResponse, **fixed) -> Context:
        """The context of ``fr`` alone: its sampling, polarity +1, nothing declared (``fixed`` overrides)."""
        return cls(fs_hz=fr.sample_rate_hz, output_order=OUTPUT_ORDER[fr.output_kind], intersample=fr.intersample,
                   **fixed)

    @property
    def bare(self) -> bool:
        """Nothing declared that the Tustin form could not carry."""
        s = self.sensor
        return self.delay_s == 0 and s.sensor_latency_s == 0 and not s.has_sensor_dynamics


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
    band_hz : (lo, hi)
        The band the bins were taken from (the sensor filters' bounds).
    records : RecordSpectra or None
        The records' own spectra on these bins (held-out prediction, :mod:`sysid.identification.heldout`).
    f_spread : (n,) float or None
        The spread of the DFT frequencies each bin averages (a thinned ETFE), None: single bins.
    """

    f_hz: np.ndarray
    response: np.ndarray
    sigma: np.ndarray
    smoothed: np.ndarray
    coherence: np.ndarray
    band_hz: tuple[float, float]
    records: RecordSpectra | None = None
    f_spread: np.ndarray | None = None

    def model(self, structure: Structure, thetas, context: Context) -> np.ndarray:
        """:func:`responses` at these bins as the bins hold the data: a thinned bin is the mean over
        its group, so the model is the mean of its values at f -+ the group's spread (equal to the
        group's mean to second order in the spread; the curvature of a mode makes the bias of the
        plain value at f as large as a held-out trial's noise, on a filter that attenuates it a
        thousandfold)."""
        if self.f_spread is None or not np.any(self.f_spread > 0):
            return responses(structure, thetas, self.f_hz, context)
        n, wide = self.f_hz.size, np.flatnonzero(self.f_spread > 0)
        f = self.f_hz - self.f_spread  # f itself for a single DFT bin
        M = responses(structure, thetas, np.concatenate([f, self.f_hz[wide] + self.f_spread[wide]]), context)
        out = M[:, :n]
        out[:, wide] = 0.5 * (out[:, wide] + M[:, n:])
        return out

    @classmethod
    def from_response(cls, fr: FrequencyResponse, mask: np.ndarray | None = None,
                      band_hz: tuple[float, float] | None = None) -> ChainData:
        sel = np.ones(fr.f_hz.size, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        # A noise-free (simulated) ETFE has sigma = 0; SIGMA_FLOOR of |G| keeps the weights finite.
        sigma = np.maximum(fr.uncertainty[sel], SIGMA_FLOOR * np.abs(fr.response[sel]))
        f = fr.f_hz[sel]
        band = (float(f[0]), float(f[-1])) if band_hz is None else (float(band_hz[0]), float(band_hz[1]))
        return cls(f_hz=f, response=fr.raw_response[sel], sigma=sigma, smoothed=fr.response[sel],
                   coherence=fr.coherence[sel], band_hz=band,
                   records=None if fr.records is None else fr.records.subset(sel),
                   f_spread=None if fr.f_spread_hz is None else fr.f_spread_hz[sel])

    def subset(self, mask) -> ChainData:
        m = np.asarray(mask)
        return replace(self, f_hz=self.f_hz[m], response=self.response[m], sigma=self.sigma[m],
                       smoothed=self.smoothed[m], coherence=self.coherence[m],
                       records=None if self.records is None else self.records.subset(m),
                       f_spread=None if self.f_spread is None else self.f_spread[m])

    def thinned(self, max_bins: int) -> ChainData:
        """At most ``max_bins`` bins, picked log-spaced, for the structure search, not the final fit.

        The search's fits take the model at each bin's frequency (``f_spread`` dropped): they compare
        structures, on which a group's curvature bias falls alike, and are the fits' cost; the final
        fit on every bin averages the model over each group (:meth:`model`)."""
        if self.f_hz.size <= max_bins:
            return replace(self, f_spread=None)
        pick = np.unique(np.searchsorted(self.f_hz, np.geomspace(self.f_hz[0], self.f_hz[-1], max_bins)))
        keep = np.zeros(self.f_hz.size, dtype=bool)
        keep[np.clip(pick, 0, self.f_hz.size - 1)] = True
        return replace(self.subset(keep), f_spread=None)

    def weight(self, kind: str) -> np.ndarray:
        """Per-bin weights of the residual: "sigma", 1/sigma_k; "robust", sqrt(w_k) /
        sqrt(sigma_k^2 + (rho |G_k|)^2) with the log-frequency weights w_k and rho = 2 %
        (:mod:`sysid.identification.bins`)."""
        from sysid.identification.bins import MODEL_ERROR_FLOOR, log_weights

        if kind == "sigma":
            return 1.0 / self.sigma
        floor = MODEL_ERROR_FLOOR * np.abs(self.smoothed)
        return np.sqrt(log_weights(self.f_hz)) / np.sqrt(self.sigma**2 + floor**2)


# ------------------------------------------------------------------------------------ responses


def _pair(w: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """The poles (B, 2) of s^2 + 2 zeta w s + w^2 (complex pair, or two real poles for zeta > 1)."""
    root = np.sqrt(np.asarray(zeta * zeta - 1.0, dtype=complex))
    return np.stack([w * (-zeta + root), w * (-zeta - root)], axis=1)


@dataclass
class _Factored:
    """A batch of rational functions num(s) / (lead prod (s - p)), with their delays; num as a gain
    times polynomial factors (:class:`sysid.sampled.FactoredNumerator`)."""

    gain: np.ndarray  # (B,)
    poles: list  # of (B, k) arrays
    lead: np.ndarray  # (B,)
    delay_s: np.ndarray  # (B,)
    factors: list = field(default_factory=list)  # of (B, m) arrays

    def times(self, num: np.ndarray, poles: np.ndarray | None = None) -> None:
        if num.shape[1] == 1:
            self.gain = self.gain * num[:, 0]
        else:
            self.factors.append(num)
        if poles is not None:
            self.poles.append(poles)

    @property
    def numerator(self) -> FactoredNumerator:
        return FactoredNumerator(self.gain, tuple(self.factors))

    def continuous(self, s: np.ndarray) -> np.ndarray:
        P = np.concatenate(self.poles, axis=1)
        num = self.numerator.at(np.broadcast_to(s[None, :], (self.gain.size, s.size)))
        den = self.lead[:, None] * np.prod(s[None, :, None] - P[:, None, :], axis=2)
        return num / den * np.exp(-s[None, :] * self.delay_s[:, None])


def _factored(structure: Structure, thetas: np.ndarray, context: Context) -> _Factored:
    """The batch's models in factored form: plant, then each factor of :data:`FACTORS`, then the
    context's declared sensor factors and gain."""
    B = thetas.shape[0]
    idx = structure.index()
    if structure.plant == "reduced":
        g, f_r, zeta = np.exp(thetas[:, 0]), np.exp(thetas[:, 1]), np.exp(thetas[:, 2])
        out = _Factored(g, [_pair(2 * np.pi * f_r, zeta)], np.ones(B), np.zeros(B))
    else:
        mm, mh, km, bm, ku, bu = np.exp(thetas[:, :6]).T
        den = np.stack([mm * mh, mm * (bm + bu) + mh * bm, mm * (km + ku) + mh * km + bm * bu,
                        bm * ku + km * bu, km * ku], axis=1)
        companion = np.zeros((B, 4, 4))
        companion[:, 0, :] = -den[:, 1:] / den[:, :1]
        companion[:, 1:, :3] = np.eye(3)
        out = _Factored(np.ones(B), [np.linalg.eigvals(companion)], den[:, 0], np.zeros(B),
                        [np.stack([mh, bm + bu, km + ku], axis=1)])
    if structure.antiresonance:
        i = idx["antiresonance"]
        wz, zz = 2 * np.pi * np.exp(thetas[:, 1] + thetas[:, i]), np.exp(thetas[:, i + 1])
        wl = wz * np.exp(thetas[:, i + 2])
        out.times(np.stack([np.ones(B), 2 * zz * wz, wz * wz], axis=1), _pair(wl, np.full(B, np.sqrt(0.5))))
    out.delay_s = thetas[:, idx["delay"]].copy() if structure.delay else np.full(B, context.delay_s)
    if structure.pole:
        w = 2 * np.pi * np.exp(thetas[:, idx["pole"]])
        out.times(w[:, None], -w[:, None] + 0j)
    if structure.rolloff:
        i = idx["rolloff"]
        w, zeta = 2 * np.pi * np.exp(thetas[:, i]), np.exp(thetas[:, i + 1])
        out.times((w * w)[:, None], _pair(w, zeta))
    hp = (np.exp(thetas[:, idx["highpass"]]), structure.highpass) if structure.highpass else None
    lp = (np.exp(thetas[:, idx["lowpass"]]), structure.lowpass) if structure.lowpass else None
    s = context.sensor
    if s.highpass_hz is not None:
        hp = (np.full(B, s.highpass_hz), s.highpass_order)
    if s.lowpass_hz is not None:
        lp = (np.full(B, s.lowpass_hz), s.lowpass_order)
    if hp is not None:
        w, order = 2 * np.pi * hp[0], hp[1]
        if order == 1:
            out.times(np.stack([np.ones(B), np.zeros(B)], axis=1), -w[:, None] + 0j)
        else:
            out.times(np.stack([np.ones(B), np.zeros(B), np.zeros(B)], axis=1), _pair(w, np.full(B, np.sqrt(0.5))))
    if lp is not None:
        w, order = 2 * np.pi * lp[0], lp[1]
        if order == 1:
            out.times(w[:, None], -w[:, None] + 0j)
        else:
            out.times((w * w)[:, None], _pair(w, np.full(B, np.sqrt(0.5))))
    out.gain = out.gain * (context.polarity * s.sensor_gain)
    out.delay_s = out.delay_s + s.sensor_latency_s
    return out


def responses(structure: Structure, thetas, f_hz, context: Context) -> np.ndarray:
    """M(f) of the module docstring for each row of ``thetas`` (B, P) at ``f_hz``: (B, N)."""
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    f = np.asarray(f_hz, dtype=float)
    if structure.filter_method(context) == "tustin" and context.intersample == "zoh":
        # the Tustin filter the bare model runs as
        s = tustin_s(f, context.fs_hz)
        g, f_r, zeta = np.exp(thetas[:, 0]), np.exp(thetas[:, 1]), np.exp(thetas[:, 2])
        w = 2 * np.pi * f_r
        return context.polarity * context.sensor.sensor_gain * g[:, None] / (
            s[None, :] ** 2 + (2 * zeta * w)[:, None] * s[None, :] + (w * w)[:, None])
    fac = _factored(structure, thetas, context)
    if context.intersample != "zoh":
        return fac.continuous(2j * np.pi * f)
    poles = np.concatenate(fac.poles, axis=1)
    return modified_z_from_poles(fac.numerator, poles, fac.lead, f, context.fs_hz, np.maximum(fac.delay_s, 0.0),
                                 output_order=context.output_order)


# ------------------------------------------------------------------------------------ the fit


@dataclass(frozen=True)
class ChainFit:
    """One structure fitted to one set of bins (:func:`fit_structure`).

    ``chi2`` is sum |M - G|^2 / sigma^2 with the ETFE's sigma; ``weights`` names the weights of the
    solution ("sigma", or "robust": a 2 % floor and log-frequency weights).
    """

    structure: Structure
    theta: np.ndarray
    chi2: float
    data: ChainData = field(repr=False)
    context: Context = field(repr=False)
    nfev: int = 0
    weights: str = "sigma"
    converged: bool = True  # False: the solver stopped at its evaluation budget

    @property
    def n_bins(self) -> int:
        return int(self.data.f_hz.size)

    @property
    def dof(self) -> float:
        """Every complex bin counts once and each real parameter absorbs half a bin."""
        return max(self.n_bins - 0.5 * self.structure.n_params, 1.0)

    @property
    def chi_rms(self) -> float:
        """sqrt(chi^2 / dof): ~1 when the model explains the data to the spread of the trials."""
        return float(np.sqrt(self.chi2 / self.dof))

    @property
    def chi_median(self) -> float:
        """sqrt(median |r/sigma|^2 / ln 2): chi_rms's robust twin (|r/sigma|^2 of a complex Gaussian
        bin is exponential, median ln 2), blind to a few bins with errors that repeat in every trial."""
        return float(np.sqrt(np.median(np.abs(self.normalised_residual()) ** 2) / np.log(2.0)))

    def response(self, f_hz=None) -> np.ndarray:
        if f_hz is None:
            return self.data.model(self.structure, self.theta, self.context)[0]
        return responses(self.structure, self.theta, f_hz, self.context)[0]

    def normalised_residual(self) -> np.ndarray:
        return (self.response() - self.data.response) / self.data.sigma

    @property
    def cost(self) -> float:
        """sum |w_k (M_k - G_k)|^2 with the weights the solution was found with (``weights``)."""
        return float(np.sum(np.abs((self.response() - self.data.response) * self.data.weight(self.weights)) ** 2))

    @property
    def plant(self) -> ReducedModel | FullModel:
        return self.structure.plant_model(self.theta, self.context)

    @property
    def chain(self) -> MeasurementChain:
        return self.structure.chain(self.theta, self.context)

    def refit(self, data: ChainData, **options) -> ChainFit:
        """This structure refitted on other bins, from this solution (this solution on them when the
        refit does not converge)."""
        try:
            return fit_structure(data, self.structure, self.context, [self.theta],
                                 **{"weights": "robust+sigma" if self.weights == "robust" else "sigma", "max_starts": 1,
                                    **options})
        except FitError:
            with np.errstate(all="ignore"):
                M = data.model(self.structure, self.theta, self.context)[0]
            return replace(self, data=data, chi2=float(np.sum(np.abs((M - data.response) / data.sigma) ** 2)))


def bounds(structure: Structure, data: ChainData, context: Context) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds of theta, f_lo and f_hi the band's edges.

    The reduced mode between f_lo/20 and f_hi (the band is chosen around the mode; a free mass's
    lies below it, and above it a roll-off's pole pair would play the mode), damping ratio 1e-3..5;
    the antiresonance between 0.05 and 0.95 times the mode (theta holds the ratio: a two-mass
    device's antiresonance at its motor lies below its structural mode, and a zero pair on the mode
    would cancel it), damping ratio 1e-3..2, its leak 0.01-0.9 times the antiresonance (the hand's
    mode below it); the delay 0 .. min(5 ms, 200 periods); a drive pole or roll-off between f_lo/4
    and the larger of 2 fs and 200 f_hi (a fast amplifier's pole lies above Nyquist), the
    roll-off's damping ratio 0.2-0.95 (two distinct poles); the sensor's high-pass corner between
    0.01 Hz and f_lo and its low-pass corner between f_hi and the larger of 2 fs and 200 f_hi:
    outside the band.
    """
    n = structure.n_params
    lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    f_lo, f_hi = data.band_hz
    fast = np.log(max(2.0 * context.fs_hz, 200.0 * f_hi))
    if structure.plant == "reduced":
        lb[1], ub[1] = np.log(f_lo / 20), np.log(min(f_hi, 0.5 * context.fs_hz))
        lb[2], ub[2] = np.log(1e-3), np.log(5.0)
    for name, i in structure.index().items():
        if name == "antiresonance":  # below the mode: the motor against the rest of the device
            lb[i:i + 3] = np.log(ANTIRESONANCE_RATIO[0]), np.log(1e-3), np.log(LEAK_RATIO[0])
            ub[i:i + 3] = np.log(ANTIRESONANCE_RATIO[1]), np.log(2.0), np.log(LEAK_RATIO[1])
        elif name == "delay":
            lb[i], ub[i] = 0.0, max_delay_s(context.fs_hz)
        elif name == "pole":
            lb[i], ub[i] = np.log(f_lo / 4), fast
        elif name == "rolloff":
            lb[i:i + 2] = np.log(f_lo / 4), np.log(0.2)
            ub[i:i + 2] = fast, np.log(0.95)
        elif name == "highpass":
            lb[i], ub[i] = np.log(0.01), np.log(f_lo)
        elif name == "lowpass":
            lb[i], ub[i] = np.log(f_hi), fast
    return lb, ub


def at_bound(fit: ChainFit) -> dict[str, tuple[str, float]]:
    """The parameters of ``fit`` at (within 1e-6 of) a bound: name -> ("lower" or "upper", the bound),
    in the parameter's own units (Hz, s, or a damping ratio)."""
    lb, ub = bounds(fit.structure, fit.data, fit.context)
    names = list(PLANT_NAMES[fit.structure.plant]) + [n for f in fit.structure.factors() for n in FACTORS[f][0]]
    out = {}
    for k, name in enumerate(names):
        for side, edge in (("lower", lb[k]), ("upper", ub[k])):
            if np.isfinite(edge) and abs(fit.theta[k] - edge) <= 1e-6 * max(1.0, abs(edge)):
                logged = name.startswith("log ")
                out[name.removeprefix("log ")] = (side, float(np.exp(edge)) if logged else float(edge))
    return out


PLANT_NAMES = {"reduced": ("log inverse_mass", "log resonance_hz", "log damping_ratio"),
               "full": tuple(f"log {n}" for n in ("motor_mass", "handle_mass", "transmission_stiffness",
                                                  "transmission_damping", "user_stiffness", "user_damping"))}


def leak_start(context: Context, antiresonance_hz: float) -> float:
    """theta's log leak ratio that puts an antiresonance factor's leak at the context's leak_hz."""
    ratio = float(context.leak_hz or 0.0) / antiresonance_hz
    return float(np.log(np.clip(ratio, LEAK_RATIO[0] * 1.01, LEAK_RATIO[1] * 0.99)))


def max_delay_s(fs_hz: float) -> float:
    return float(min(MAX_DELAY_S, MAX_DELAY_SAMPLES / fs_hz))


def fit_structure(data: ChainData, structure: Structure, context: Context, starts, *, weights: str = "sigma",
                  max_nfev: int = 200, max_starts: int = 3, tol: float = 1e-10) -> ChainFit:
    """Weighted complex least squares of ``structure`` from the best of ``starts``.

    Parameters
    ----------
    data : ChainData
    structure : Structure
    context : Context
    starts : sequence of array_like
        Start vectors theta; the first (e.g. a smaller nested fit, extended) is always polished,
        then the others in the order of their initial cost, at most ``max_starts`` in all.
    weights : {"sigma", "robust", "robust+sigma"}
        "sigma": 1/sigma. "robust+sigma": solve first with a 2 % floor on sigma and log-frequency
        weights, then polish with pure sigma from there: on low-SNR two-mass data a pure-sigma fit
        from the feature start can trade the noisy structural band for the precise low-frequency
        bins. The polished solution is kept when its chi_rms is at most ROBUST_FALLBACK_CHI, else
        the robust one (the misfit, not the noise, then decides, and the robust weights treat every
        decade alike). "robust": the first stage alone, as the structure search does (its
        comparisons are by held-out prediction, and the chosen structure is refitted with both).
    max_nfev : int
        Evaluations for the first start (a third, at least 40, for the others).
    tol : float
        the solver's xtol and ftol (the search's comparisons need far less than the final
        fit's 1e-10).

    Returns
    -------
    ChainFit

    Raises
    ------
    FitError
        No start gave a finite solution.
    """

    lb, ub = bounds(structure, data, context)
    inner = np.where(np.isfinite(ub - lb), 1e-9 * (ub - lb), 0.0)  # strictly inside, as TRF wants
    starts = [np.clip(np.asarray(t, dtype=float), lb + inner, ub - inner) for t in starts]
    if not starts:
        raise FitError(f"no start values for the {structure.label()} fit")
    pure = data.weight("sigma")
    check_choice(weights, ("sigma", "robust", "robust+sigma"), "weights")
    first = _Residual(structure, data, context, pure if weights == "sigma" else data.weight("robust"))
    with np.errstate(all="ignore"):
        if len(starts) > max_starts:
            c0 = first.costs(np.array(starts))
            order = [0] + [i for i in np.argsort(c0) if i != 0]
            starts = [starts[i] for i in order[:max_starts]]
        best = None
        for k, theta0 in enumerate(starts):
            sol = _solve(first, theta0, (lb, ub), max_nfev if k == 0 else max(max_nfev // 3, 40), tol)
            if sol is not None and (best is None or sol.cost < best.cost):
                best = sol
        if best is None:
            raise FitError(f"the {structure.label()} fit did not converge from any starting point")
        used = "sigma" if weights == "sigma" else "robust"
        if weights == "robust+sigma":
            polished = _solve(_Residual(structure, data, context, pure), best.x, (lb, ub), max_nfev, tol)
            dof = max(data.f_hz.size - 0.5 * structure.n_params, 1.0)
            if polished is not None and 2 * polished.cost / dof <= ROBUST_FALLBACK_CHI**2:
                best, used = polished, "sigma"
    theta = best.x
    chi2 = float(np.sum(np.abs((data.model(structure, theta, context)[0] - data.response) / data.sigma) ** 2))
    return ChainFit(structure=structure, theta=theta, chi2=chi2, data=data, context=context, nfev=int(best.nfev),
                    weights=used, converged=bool(best.converged))


def by_initial_cost(data: ChainData, structure: Structure, context: Context, starts, *,
                    weights: str = "sigma") -> list[np.ndarray]:
    """``starts`` (clipped into the bounds) in the order of their cost on ``data`` with ``weights``
    (as :func:`fit_structure`'s first stage), lowest first."""
    lb, ub = bounds(structure, data, context)
    starts = [np.clip(np.asarray(t, dtype=float), lb, ub) for t in starts]
    if len(starts) < 2:
        return starts
    with np.errstate(all="ignore"):
        costs = _Residual(structure, data, context, data.weight(weights.split("+")[0])).costs(np.array(starts))
    return [starts[i] for i in np.argsort(np.where(np.isfinite(costs), costs, np.inf), kind="stable")]


class _Residual:
    """The weighted residual (real and imaginary parts stacked) and its forward-difference Jacobian,
    both from one batched evaluation of :func:`responses`."""

    def __init__(self, structure: Structure, data: ChainData, context: Context, weight: np.ndarray):
        self.structure, self.data, self.context, self.weight = structure, data, context, weight
        self._cache: tuple[bytes, np.ndarray] | None = None

    def complex(self, thetas: np.ndarray) -> np.ndarray:
        M = self.data.model(self.structure, thetas, self.context)
        return (M - self.data.response[None, :]) * self.weight[None, :]

    def costs(self, thetas: np.ndarray) -> np.ndarray:
        return np.sum(np.abs(self.complex(thetas)) ** 2, axis=1)

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        r = self.complex(theta[None, :])[0]
        return np.concatenate([r.real, r.imag])

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        step = np.where(np.arange(theta.size) == self._delay_index(), 1e-3 / self.context.fs_hz,
                        1e-7 * np.maximum(1.0, np.abs(theta)))
        rows = np.vstack([theta, theta + np.diag(step)])
        r = self.complex(rows)
        d = (r[1:] - r[0][None, :]) / step[:, None]
        return np.concatenate([d.real, d.imag], axis=1).T

    def _delay_index(self) -> int:
        return self.structure.index().get("delay", -1)


def _solve(residual: _Residual, theta0: np.ndarray, bounds_: tuple[np.ndarray, np.ndarray], max_nfev: int,
           tol: float = 1e-10) -> Solution | None:
    try:
        sol = levenberg_marquardt(residual, residual.jacobian, theta0, bounds_, max_nfev=max_nfev, xtol=tol, ftol=tol)
    except (ValueError, np.linalg.LinAlgError):
        return None
    return sol if np.isfinite(sol.cost) else None
