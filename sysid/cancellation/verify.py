"""Verifying the cancellation: how much it attenuates the internal loop (paper Sec. 5, Fig. 11; Eq. 6).

Two estimates of the attenuation factor A(f) = |Gf| / |Gf - Ghat|, both in the sampled domain of
the log (rate fs), so that model and data describe the same thing:

Data-based, the exported filter's (the figure reported first, as the paper's Fig. 11)
    For each trial, y_hat = lfilter(b, a, F) with the filter ``teleid export`` writes
    (:func:`sysid.cancellation.filter_design.model_filter`, or the FILTER.json given), passed
    through the sensor's own chain and nothing else (:func:`measurement_filter`: its gain,
    polarity, latency, high-pass and low-pass, and for a velocity or acceleration sensor its
    derivative), y_mu = y - y_hat (Eq. 5); then H1 of y and of y_mu against F, Welch's cross- over
    auto-spectrum summed over the trials (:func:`sysid.attenuation.welch`, Hann segments at 50 %
    overlap), at the resolution the band needs (:func:`sysid.attenuation.resolution_hz`: a tenth of
    the structural mode's half-power width 2 zeta f, at most a twentieth of the band; the full
    model's mode, else the reduced model's), not the record's: an unaveraged bin's own noise caps
    the figure. The estimates where the force has energy (MIN_INPUT_FRACTION) are kept, converted
    to position as ``teleid fit`` converts them (divided by (j w)^n), and A = |H1(y)| / |H1(y_mu)|.
    The sensor's factors are in y and in y_hat alike, so A is the loop's. Beside it the noise
    ceiling, the median attenuation a perfect filter reaches with this estimator on these trials
    (:func:`sysid.attenuation.median_ceiling` of :meth:`sysid.attenuation.Averaged.ceiling`, the
    noise taken from the cancelled output); a figure within NOISE_LIMITED of it is a lower
    bound ("noise-limited: at least").
Readings of the chain's split (:meth:`sysid.chain.Chain.readings`)
    A fitted sensor factor (high-pass, low-pass, latency) may be the device's, and a drive pole or
    roll-off the sensor's, unless MODEL.json's ``sensor`` settles it. y_mu is the reading "as
    fitted"; under reading r the prediction is m_r y_hat (:meth:`sysid.chain.Reading.multiplier`),
    and since H1(y_hat) = M, the measurement filter's response,
    H1(y - m_r y_hat) = H1(y_mu) - (m_r - 1) M, on the same Welch estimates. The model's Gf becomes
    Gf / m_r (a sensor factor read as the device's is in the device's response, a device factor
    read as the sensor's is not), Ghat stays. The headline figures, ``--min-attenuation``'s check
    and the arrays are the worse reading's (the lowest data median over the band).
Model-based (secondary)
    (Not computed, with a warning, when MODEL.json holds no full model.)
    Gf is the fitted full model's exact zero-order-hold response at fs through its fitted drive
    (:func:`model_responses`) and, when the filter carries it, its delay; Ghat is the cancellation
    filter's own (b, a) (:func:`sysid.sampled.filter_response`).

Both are summarised over the band of interest (minimum and median over the Welch estimates in the
band, so both use the same frequencies) and around the structural mode (median over the estimates
within +-5 % of it: the mode's peak is narrow); the same figures over the reduced model's fit band
are reported separately (``fit_band``), the band where the model claims to work.

Default band: the estimates where the logs' own (Welch) coherence is at least 0.5 (MIN_BAND_COHERENCE: elsewhere
the output is mostly not the force's doing, and an attenuation there measures noise) in a range:
with a testbed (``--loop``), from the lowest frequency with data to the internal loop's crossover
(the highest frequency where the standard or the cancelled loop reaches its stability limit, the
Nyquist locus's negative-real-axis crossing, times 1.2), where the loop lives: a model that is
accurate at its fit band and amplifies the loop elsewhere (near the antiresonance, where Gf is
small and any Ghat is large) is caught there; without one, the reduced model's fit band. Never past
0.95 of Nyquist. Warnings name every frequency range in the band where

* the cancellation over-estimates the response so that Eq. 6 changes sign:
  Re((Gf - Ghat)/Gf) < 0, i.e. the cancelled loop gain points the other way than the plain one;
* the cancellation amplifies the loop: A < 1 (with the worst value and where it is).

Stability (with a testbed): lam_max of the discrete contact loop (:func:`sysid.teleoperation.internal_loop.lambda_max`)
without and with cancellation (the filter discretised at the testbed's loop rate), their ratio,
the gain and phase margins of both loops at a given lam, and the loop gains L1 themselves (for the
loop-gain figure). The master is the full model, or the reduced one when the data did not support
two masses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sysid.attenuation import NOISE_LIMITED, Averaged, Estimator, attenuation, median_ceiling, resolution_hz, welch
from sysid.cancellation.filter_design import model_filter
from sysid.chain import Gain, Reading
from sysid.checks import check_band, check_positive
from sysid.errors import InputError, ParameterError
from sysid.identification.verdicts import MIN_ATTENUATION
from sysid.io.atomic import json_safe
from sysid.io.model_file import ModelFile
from sysid.sampled import DiscreteFilter, tustin, zoh_filter

__all__ = [
    "BAND_NYQUIST_FRACTION",
    "CROSSOVER_MARGIN",
    "DEFAULT_BAND_FACTORS",
    "MIN_BAND_COHERENCE",
    "MIN_INPUT_FRACTION",
    "MODEL_GRID_POINTS",
    "MODE_WINDOW",
    "BandFigures",
    "LoopMargins",
    "StabilityReport",
    "VerifyOptions",
    "ReadingFigures",
    "VerifyResult",
    "cancelled_positions",
    "default_band",
    "fit_band",
    "frequency_ranges",
    "measurement_filter",
    "model_responses",
    "sign_change",
    "stability",
    "verify",
]

MODE_WINDOW = 0.05  # relative half-width of the "at the structural mode" window


DEFAULT_BAND_FACTORS = (2.0 / 3.0, 1.5)


CROSSOVER_MARGIN = 1.2  # the band contains each stability-limit frequency within this factor


BAND_NYQUIST_FRACTION = 0.95


MODEL_GRID_POINTS = 600


MIN_BAND_COHERENCE = 0.5  # the default band's estimates: where the logs' own coherence is at least this


MIN_INPUT_FRACTION = 1e-4  # estimates kept where the force's power is at least this of its peak (as the ETFE's bins)


@dataclass(frozen=True)
class LoopMargins:
    lam: float
    gain_margin: float  # lam_max / lam (inf if never unstable)
    phase_margin_deg: float  # nan when |lam L1| < 1 everywhere
    crossover_hz: float


@dataclass(frozen=True)
class StabilityReport:
    """Predicted stability of the contact loop (Eq. 1 and Eq. 6, discrete, with delay)."""

    lambda_max_standard: float
    lambda_max_cancellation: float
    ratio: float
    frequency_standard_hz: float
    frequency_cancellation_hz: float
    rate_hz: float
    delay_samples: int
    margins_standard: LoopMargins
    margins_cancellation: LoopMargins
    f_hz: np.ndarray | None = field(default=None, repr=False)  # the grid L1 was evaluated on [Hz]
    loop_standard: np.ndarray | None = field(default=None, repr=False)  # L1 per unit gain, Eq. 1
    loop_cancellation: np.ndarray | None = field(default=None, repr=False)  # L1 per unit gain, Eq. 6

    def to_dict(self) -> dict:
        """verify's ``stability`` section (infinite margins stay floats until json_safe); the loop
        gains' arrays are for the figure, not the JSON."""
        return {
            "lambda_max_standard": self.lambda_max_standard,
            "lambda_max_cancellation": self.lambda_max_cancellation,
            "ratio": self.ratio,
            "frequency_standard_hz": self.frequency_standard_hz,
            "frequency_cancellation_hz": self.frequency_cancellation_hz,
            "rate_hz": self.rate_hz,
            "delay_samples": self.delay_samples,
            "margins": {
                name: {"lambda": m.lam, "gain_margin": m.gain_margin, "phase_margin_deg": m.phase_margin_deg,
                       "crossover_hz": m.crossover_hz}
                for name, m in (("standard", self.margins_standard), ("cancellation", self.margins_cancellation))
            },
        }


@dataclass(frozen=True)
class ReadingFigures:
    """The medians over a band under one reading of the chain's split (:class:`sysid.chain.Reading`)."""

    reading: str
    data_median: float
    model_median: float

    def to_dict(self) -> dict:
        return {"reading": self.reading, "data_median": self.data_median, "model_median": self.model_median}


@dataclass(frozen=True)
class BandFigures:
    """The attenuation summarised over one band (the reduced model's fit band, in ``fit_band``): the
    worse reading's figures, the data's noise ceiling, and every reading's medians."""

    band_hz: tuple[float, float]
    source: str
    model_min: float
    model_median: float
    data_min: float
    data_median: float
    n_bins: int
    ceiling_median: float = float("nan")
    readings: tuple[ReadingFigures, ...] = ()

    @property
    def noise_limited(self) -> bool:
        """The data figure is within NOISE_LIMITED of its ceiling: a lower bound."""
        return bool(np.isfinite(self.ceiling_median) and self.data_median >= NOISE_LIMITED * self.ceiling_median)

    def to_dict(self) -> dict:
        return {"band_hz": [float(self.band_hz[0]), float(self.band_hz[1])], "band_source": self.source,
                "model_min": self.model_min, "model_median": self.model_median, "data_min": self.data_min,
                "data_median": self.data_median, "n_bins": int(self.n_bins),
                "data_ceiling_median": self.ceiling_median, "noise_limited": self.noise_limited,
                "readings": [r.to_dict() for r in self.readings]}


@dataclass(frozen=True)
class VerifyResult:
    """Everything ``teleid verify`` reports and plots (arrays over the Welch estimates unless noted;
    those of the data and the model under the worse reading of the chain's split)."""

    band_hz: tuple[float, float]
    band_source: str
    structural_hz: float | None
    f_hz: np.ndarray
    etfe_raw: np.ndarray  # Welch H1 of the logged output, as position [m/N]
    etfe_cancelled: np.ndarray  # Welch H1 of y - y_hat, as position [m/N]
    model_raw: np.ndarray  # Gf_zoh at f_hz
    model_cancelled: np.ndarray  # Gf_zoh - Ghat at f_hz
    attenuation_data: np.ndarray
    attenuation_model: np.ndarray
    model_min: float
    model_median: float
    data_min: float
    data_median: float
    model_at_mode: float | None
    data_at_mode: float | None
    n_band_bins: int
    filter: DiscreteFilter
    model_f_hz: np.ndarray  # a log grid for plotting the model
    model_raw_grid: np.ndarray
    model_cancelled_grid: np.ndarray
    warnings: tuple[str, ...] = ()
    stability: StabilityReport | None = None
    n_trials: int = 0
    fit_band: BandFigures | None = None  # the same figures over the reduced model's fit band
    band_given: bool = False  # the band is --band's
    estimator: Estimator | None = None  # how the data's spectra were averaged
    ceiling_median: float = float("nan")  # the data figure's noise ceiling over the band
    readings: tuple[ReadingFigures, ...] = ()  # every reading's medians over the band, "as fitted" first
    extra: dict = field(default_factory=dict)

    @property
    def band_figures(self) -> BandFigures:
        """The figures over the band of interest."""
        return BandFigures(self.band_hz, self.band_source, self.model_min, self.model_median, self.data_min,
                           self.data_median, self.n_band_bins, self.ceiling_median, self.readings)

    @property
    def noise_limited(self) -> bool:
        return self.band_figures.noise_limited

    @property
    def check_figures(self) -> BandFigures:
        """The figures ``--min-attenuation`` checks: over ``--band`` when given, else over the fit band
        (where the model claims to work; the whole range's median mixes in bins the cancellation
        is not meant to touch), else over the band."""
        if self.fit_band is not None and not self.band_given:
            return self.fit_band
        return self.band_figures

    def to_dict(self) -> dict:
        """The ``--json`` object (README: ``attenuation``, ``warnings``, ``stability`` and more keys);
        non-finite numbers become null (:func:`sysid.io.atomic.json_safe`)."""
        att = {
            "band_hz": [float(self.band_hz[0]), float(self.band_hz[1])],
            "band_source": self.band_source,
            "model_min": self.model_min,
            "model_median": self.model_median,
            "data_min": self.data_min,
            "data_median": self.data_median,
            "structural_hz": self.structural_hz,
            "model_at_mode": self.model_at_mode,
            "data_at_mode": self.data_at_mode,
            "mode_window": MODE_WINDOW,
            "n_bins": int(self.n_band_bins),
            "sample_rate_hz": float(self.filter.sample_rate_hz),
            "estimator": None if self.estimator is None else self.estimator.to_dict(),
            "data_ceiling_median": self.ceiling_median,
            "noise_limited": self.noise_limited,
            "readings": [r.to_dict() for r in self.readings],
        }
        d = {
            "attenuation": att,
            "warnings": list(self.warnings),
            "filter": {"b": self.filter.b.tolist(), "a": self.filter.a.tolist(),
                       "sample_rate_hz": self.filter.sample_rate_hz, "prewarp_hz": self.filter.prewarp_hz},
            "n_trials": int(self.n_trials),
        }
        if self.fit_band is not None:
            att["fit_band"] = self.fit_band.to_dict()
        if self.stability is not None:
            d["stability"] = self.stability.to_dict()
        d.update(self.extra)
        return json_safe(d)


def cancelled_positions(forces, positions, tf: DiscreteFilter) -> np.ndarray:
    """x_mu = x - lfilter(b, a, F) per trial (Eq. 5 with the exported filter), shape (trials, n)."""
    from scipy.signal import lfilter

    F = np.atleast_2d(np.asarray(forces, dtype=float))
    X = np.atleast_2d(np.asarray(positions, dtype=float))
    return X - lfilter(tf.b, tf.a, F, axis=-1)


def model_responses(model: ModelFile, tf: DiscreteFilter, f_hz, *, include_delay: bool = True
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(Gf, Gf - Ghat) at ``f_hz`` in the filter's sampled domain.

    Gf is the fitted full model sampled as the fit sampled it (the exact zero-order hold of
    e^{-s tau} Gf(s) D(s) R(s), :meth:`sysid.chain.Chain.response`, or the continuous response for a
    band-limited input), through the fitted drive and, with ``include_delay``, the fitted delay:
    the motion the loop's position reading shows, from which the filter's prediction is subtracted
    (the sensor's factors are the identification's, not the loop's).
    """
    if model.full is None:
        raise InputError(f"{model.source}: holds no full model (section 'full' is null); "
                         "the model-based attenuation needs one")
    f_hz = np.asarray(f_hz, dtype=float)
    chain = model.full_chain.drive(include_delay=include_delay)
    Gf = chain.response(model.full, f_hz, tf.sample_rate_hz, intersample=model.intersample, sensor=False)
    return Gf, Gf - tf.response(f_hz)


def measurement_filter(model: ModelFile, loop_filter: DiscreteFilter, output_kind: str) -> DiscreteFilter:
    """The filter whose output is the exported filter's prediction as the log measures it.

    The prediction passes through the sensor's own chain and nothing else: its gain and polarity,
    its latency, its high-pass and low-pass (declared with ``teleid fit --sensor``, or fitted outside
    the fit band), and for a velocity or acceleration sensor its derivative s^n. A delay the filter
    leaves out (``--without-delay``) is the sensor's by that statement, and is the sensor's latency
    here. The loop filter itself is the prediction when the sensor adds nothing (a position log).
    Otherwise g e^{-s (tau + tau_s)} s^n Ghat(s) D(s) R(s) S(s) L(s) is discretised as the loop
    filter is: with Tustin (the same prewarp) when the loop filter is Tustin and the sensor has no
    latency, so that the figure keeps the loop filter's own discretisation error; else exactly, the
    zero-order hold with the delay (:func:`sysid.sampled.zoh_filter`).
    """
    assert model.reduced is not None
    chain = model.reduced_chain
    if abs(loop_filter.delay_s - chain.delay_s) > 1e-12:
        chain = chain.delay_as_sensor_latency()
    n = {"position": 0, "velocity": 1, "acceleration": 2}[output_kind]
    plain = all(isinstance(f, Gain) and f.gain * f.polarity == 1 for f in chain.sensor().factors)
    if n == 0 and plain:
        return loop_filter
    num, den = chain.tf(model.reduced, sensor=True)
    if n:
        num = np.polymul(num, np.r_[1.0, np.zeros(n)])
    fs = loop_filter.sample_rate_hz
    latency = chain.measured_delay_s - chain.delay_s
    if loop_filter.method == "tustin" and latency == 0:
        b, a = tustin(num, den, fs, prewarp_hz=loop_filter.prewarp_hz)
        return DiscreteFilter(b, a, fs, method="tustin", prewarp_hz=loop_filter.prewarp_hz, reduced=model.reduced)
    return zoh_filter(num, den, fs, delay_s=chain.measured_delay_s, reduced=model.reduced)


def sign_change(raw, cancelled, sigma=0.0) -> np.ndarray:
    """Where Eq. 6 changes sign: Re((Gf - Ghat)/Gf) < 0 (the model over-estimates the response),
    by more than 2 ``sigma`` (the uncertainty of ``cancelled``; 0 for a model's curves): where the
    cancelled response is at the data's noise its sign is the noise's, not the model's."""
    raw = np.asarray(raw)
    cancelled = np.asarray(cancelled)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.real(cancelled * np.conj(raw)) / np.abs(raw) < -2.0 * np.asarray(sigma)


def frequency_ranges(f_hz, mask) -> list[tuple[float, float]]:
    """Contiguous runs of ``mask`` as (first, last) frequencies."""
    f_hz = np.asarray(f_hz)
    mask = np.asarray(mask, dtype=bool)
    padded = np.concatenate([[False], mask, [False]]).astype(int)
    edges = np.flatnonzero(np.diff(padded))
    return [(float(f_hz[s]), float(f_hz[e - 1])) for s, e in zip(edges[::2], edges[1::2], strict=True)]


def _describe(ranges, limit: int = 4) -> str:
    parts = [f"{lo:.4g} Hz" if lo == hi else f"{lo:.4g}-{hi:.4g} Hz" for lo, hi in ranges[:limit]]
    more = len(ranges) - limit
    return ", ".join(parts) + (f" and {more} more range(s)" if more > 0 else "")


def default_band(model: ModelFile, fs_hz: float, *, limit_hz: Sequence[float | None] | None = None,
                 f_data_hz: tuple[float, float] | None = None) -> tuple[tuple[float, float], str]:
    """The range of the band of interest and where it came from (module docstring); the figures use
    its bins where the logs' coherence is at least MIN_BAND_COHERENCE.

    Parameters
    ----------
    model : ModelFile
    fs_hz : float
        The logs' rate [Hz].
    limit_hz : sequence of float, optional
        The loop's stability-limit frequencies (standard, cancelled) [Hz]: with them the range runs
        from the lowest frequency with data to the loop's crossover; without, it is the fit band
        (:func:`fit_band`).
    f_data_hz : (lo, hi), optional
        The lowest and highest frequencies with data.
    """
    if limit_hz is None:
        (lo, hi), source = fit_band(model, fs_hz)
        if f_data_hz is not None:
            lo, hi = max(lo, f_data_hz[0]), min(hi, f_data_hz[1])
        return (float(lo), float(hi)), f"the fit band ({source})"
    lo, hi = f_data_hz if f_data_hz is not None else fit_band(model, fs_hz)[0]
    source = "from the lowest frequency with data"
    limits = [f for f in limit_hz if f is not None and np.isfinite(f) and f > 0]
    if limits:
        crossover = CROSSOVER_MARGIN * max(limits)
        if crossover < hi:
            hi = crossover
            source += f" to the loop's crossover ({CROSSOVER_MARGIN:g} x {max(limits):.4g} Hz)"
        else:
            source += " to the highest (below the loop's crossover)"
    else:
        source += " to the highest (the loop never crosses over)"
    hi = min(hi, BAND_NYQUIST_FRACTION * fs_hz / 2)
    return (float(lo), float(hi)), source


def fit_band(model: ModelFile, fs_hz: float) -> tuple[tuple[float, float], str]:
    """The band the reduced model was fitted over (MODEL.json's ``reduced.band_hz``), else [2/3, 3/2]
    times the structural resonance; never past 0.95 of Nyquist."""
    if model.reduced_band_hz is not None:
        lo, hi = model.reduced_band_hz
        source = "reduced model's band_hz"
    else:
        fr = model.structural_resonance_hz
        if fr is None:
            raise InputError(f"{model.source}: no structural resonance to centre the band on; give --band LO HI")
        lo, hi = fr * DEFAULT_BAND_FACTORS[0], fr * DEFAULT_BAND_FACTORS[1]
        source = f"[{DEFAULT_BAND_FACTORS[0]:.3g}, {DEFAULT_BAND_FACTORS[1]:.3g}] x structural resonance"
    return (float(lo), float(min(hi, BAND_NYQUIST_FRACTION * fs_hz / 2))), source


def _check_filter_rate(tf: DiscreteFilter, fs_hz: float, what: str) -> None:
    if abs(tf.sample_rate_hz - fs_hz) > 1e-9 * fs_hz:
        raise InputError(
            f"the filter runs at {tf.sample_rate_hz:g} Hz but {what} at {fs_hz:g} Hz; export it at "
            f"{fs_hz:g} Hz (teleid export --rate {fs_hz:g}) or verify without --filter"
        )


def stability(model: ModelFile, testbed, *, lam: float = 1.0, prewarp_hz: float | None = None,
              f_hz=None, cancellation_filter: DiscreteFilter | None = None,
              include_delay: bool = True) -> tuple[StabilityReport, DiscreteFilter]:
    """lam_max without and with cancellation on ``testbed``'s contact loop, and margins at ``lam``.

    The master is the fitted full model behind its fitted drive chain (its delay, unless
    ``include_delay`` is False, drive pole and roll-off: a real rig's latency is in the internal
    loop as it is in the filter), or, when the data did not support the two-mass structure, the
    reduced model alone (one mass-spring-damper behind its chain); the testbed gives the slave, the
    wall, the loop's rate and delay. The filter
    is the model's at the loop's rate (or ``cancellation_filter``). The report carries L1 of both
    loops on the grid ``f_hz`` for the loop-gain figure.
    """
    from sysid.teleoperation.device_testbed import testbed_from_model
    from sysid.teleoperation.internal_loop import (
        Compensation,
        contact_loop_response,
        default_grid,
        lambda_max_from_response,
        margins,
    )

    if model.reduced is None:
        raise InputError(f"{model.source}: the loop analysis needs the reduced model (the filter)")
    lam = check_positive(lam, "lam")
    fs = testbed.loop.rate_hz
    if cancellation_filter is None:
        tf = model_filter(model, fs, prewarp_hz=prewarp_hz, include_delay=include_delay)
    else:
        _check_filter_rate(cancellation_filter, fs, "the testbed's loop")
        tf = cancellation_filter
    if f_hz is None:
        f_hz = default_grid(fs, n=20000)
    master, fitted = (model.full, model.full_chain) if model.full is not None else (model.reduced, model.reduced_chain)
    chain = fitted.drive(include_delay=include_delay)
    device = testbed_from_model(master, testbed, chain=chain, name="verify")
    L_std = contact_loop_response(master, device, f_hz)
    L_can = contact_loop_response(master, device, f_hz, compensation=Compensation(cancel_ba=tf.ba))
    lim_s = lambda_max_from_response(f_hz, L_std)
    lim_c = lambda_max_from_response(f_hz, L_can)
    ms, mc = margins(f_hz, L_std, lam), margins(f_hz, L_can, lam)
    ratio = lim_c.lambda_max / lim_s.lambda_max if np.isfinite(lim_s.lambda_max) else float("nan")
    report = StabilityReport(
        lambda_max_standard=lim_s.lambda_max,
        lambda_max_cancellation=lim_c.lambda_max,
        ratio=float(ratio),
        frequency_standard_hz=lim_s.frequency_hz,
        frequency_cancellation_hz=lim_c.frequency_hz,
        rate_hz=float(fs),
        delay_samples=int(testbed.loop.delay_samples),
        margins_standard=LoopMargins(lam, ms.gain_margin, ms.phase_margin_deg, ms.crossover_hz),
        margins_cancellation=LoopMargins(lam, mc.gain_margin, mc.phase_margin_deg, mc.crossover_hz),
        f_hz=np.asarray(f_hz, dtype=float),
        loop_standard=L_std,
        loop_cancellation=L_can,
    )
    return report, tf


def _window_median(f_hz, values, centre_hz) -> float | None:
    if centre_hz is None:
        return None
    sel = np.abs(np.asarray(f_hz) - centre_hz) <= MODE_WINDOW * centre_hz
    if not sel.any():
        return None
    return float(np.median(np.asarray(values)[sel]))


@dataclass(frozen=True)
class VerifyOptions:
    """What ``teleid verify`` lets the user choose.

    Attributes
    ----------
    band_hz : (lo, hi), optional
        Overrides the default band (module docstring); lo < hi < Nyquist.
    testbed : sysid.testbed.Testbed, optional
        Adds the loop analysis (slave, wall, loop rate, delay) and ends the default band at the
        loop's crossover.
    lam : float
        Force-feedback gain at which margins are reported.
    prewarp_hz : float, optional
        Prewarp of the Tustin map, as given to ``teleid export``.
    resolution_hz : float, optional
        The data estimate's resolution [Hz] (default :func:`sysid.attenuation.resolution_hz` of the
        band and the structural mode); Welch's segments are 1 / resolution long, or shorter where the
        trials would give fewer than :data:`sysid.attenuation.MIN_AVERAGES` of them.
    cancellation_filter : DiscreteFilter, optional
        An exported filter (``teleid export``, :func:`sysid.io.filter_file.load_filter`) to verify instead
        of discretising the model's reduced model; its rate must be the logs' rate (and the
        testbed's loop rate, with ``testbed``); position logs only.
    include_delay : bool
        As ``teleid export --without-delay``: whether the filter carries the fitted delay.
    """

    band_hz: tuple[float, float] | None = None
    testbed: object = None
    lam: float = 1.0
    prewarp_hz: float | None = None
    resolution_hz: float | None = None
    cancellation_filter: DiscreteFilter | None = None
    include_delay: bool = True


def verify(model: ModelFile, recording, options: VerifyOptions = VerifyOptions()) -> VerifyResult:
    """Model- and data-based attenuation of the internal loop, with warnings and (optionally) stability.

    Parameters
    ----------
    model : ModelFile
        Needs the reduced model (the filter) and the full model (the model-based figure).
    recording : sysid.io.recording.Recording
        The logs: force [N] in; position [m], velocity or acceleration out (converted as the fit
        converts them); all trials equally long. Held-out trials of the rig (not those the model
        was fitted to) make an honest check.
    options : VerifyOptions

    Returns
    -------
    VerifyResult

    Notes
    -----
    A(f) = |Gf(e^{jwT})| / |Gf(e^{jwT}) - Ghat(e^{jwT})| (Eq. 6 over Eq. 1 at equal mu, lam, Gs);
    from data, A = |H1(y)| / |H1(y - y_hat)|, Welch's H1 at the resolution the band needs, under
    every reading of the chain's split, the worse one reported. See the module docstring.

    Examples
    --------
    The testbed's own structural mode as the reduced model, on a noise-free log of the paper's sweep:

    >>> import numpy as np
    >>> from sysid.cancellation.filter_design import reduced_from_truth
    >>> from sysid.cancellation.verify import verify
    >>> from sysid.identification.excitation import SweepDesign, swept_sine
    >>> from sysid.io.model_file import model_dict, model_from_dict
    >>> from sysid.io.recording import Recording, Trial
    >>> from sysid.simulated_rig import simulate_master
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> truth = DEFAULT_TESTBED.master_model()
    >>> model = model_from_dict(model_dict(truth, reduced_from_truth(truth), sample_rate_hz=5000.0))
    >>> exc = swept_sine(SweepDesign())
    >>> x = simulate_master(DEFAULT_TESTBED.ideal(), exc.force_n, exc.sample_rate_hz)
    >>> result = verify(model, Recording((Trial("t1", exc.force_n, x),), exc.sample_rate_hz))
    >>> [round(f) for f in result.fit_band.band_hz], bool(result.data_at_mode > 10)
    ([48, 108], True)
    """
    o = options
    fs = _checked_logs(model, recording, o.cancellation_filter)
    band_hz = None if o.band_hz is None else check_band(o.band_hz, fs)
    if o.resolution_hz is not None:
        check_positive(o.resolution_hz, "resolution_hz")
    tf = _filter_to_verify(model, fs, o.prewarp_hz, o.cancellation_filter, o.testbed, o.include_delay)
    stab = None
    if o.testbed is not None:
        stab, _ = stability(model, o.testbed, lam=o.lam, prewarp_hz=o.prewarp_hz,
                            cancellation_filter=o.cancellation_filter, include_delay=o.include_delay)
    band = _band_of_interest(model, fs, _excited_range(recording), band_hz, stab)
    resolution = o.resolution_hz or resolution_hz(band.hz, *_structural_mode(model))
    cmp = _compared(model, recording, tf, measurement_filter(model, tf, recording.output_kind), resolution,
                    o.include_delay)
    _enough_bins(cmp, band)
    return _result(model, cmp, band, tf, stab, n_trials=len(recording.trials))


@dataclass(frozen=True)
class _Band:
    """A band of interest; ``coherent``: only its bins with coherence >= MIN_BAND_COHERENCE count."""

    hz: tuple[float, float]
    source: str
    given: bool = False
    coherent: bool = False

    def mask(self, cmp: _Comparison, band_hz=None) -> np.ndarray:
        lo, hi = self.hz if band_hz is None else band_hz
        sel = (cmp.f_hz >= lo) & (cmp.f_hz <= hi)
        if self.coherent:
            sel &= np.where(np.isfinite(cmp.coherence), cmp.coherence >= MIN_BAND_COHERENCE, True)
        return sel


@dataclass(frozen=True)
class _Comparison:
    """The Welch estimates where the force has energy, with the data's and the model's response before
    and after cancellation; the 2-D arrays have a row per reading of the chain's split."""

    fs_hz: float
    f_hz: np.ndarray
    estimator: Estimator
    readings: tuple[Reading, ...]  # "as fitted" first
    data_raw: np.ndarray  # H1 of y, as position
    data_cancelled: np.ndarray  # (readings, n): H1 of y - m y_hat, as position
    model_raw: np.ndarray  # (readings, n): Gf under each reading (NaN without a full model)
    model_cancelled: np.ndarray  # (readings, n): that less Ghat
    include_delay: bool
    coherence: np.ndarray  # of the raw output
    ceiling: np.ndarray  # per estimate, the median attenuation a perfect filter reaches
    cancelled_sigma: np.ndarray  # the rms of the noise in data_cancelled (the same in every reading)


def _checked_logs(model: ModelFile, recording, given: DiscreteFilter | None) -> float:
    """The logs' rate, once the model has a filter to verify and the logs are equal-length records."""
    if model.reduced is None:
        raise InputError(f"{model.source}: holds no reduced model (section 'reduced' is null); nothing to verify")
    if given is not None and recording.output_kind != "position":
        raise InputError(
            f"{', '.join(recording.sources) or 'log'}: output kind is {recording.output_kind!r}; an exported "
            "filter predicts a position, which such a log does not measure: verify without --filter (the "
            "model's prediction is then sampled as the sensor measures it)"
        )
    lengths = {len(t) for t in recording.trials}
    if len(lengths) != 1:
        raise InputError(f"trials have different lengths {sorted(lengths)}; cut the logs to one length")
    for t in recording.trials:
        if np.all(t.force == t.force[0]):
            raise InputError(f"{t.source or 'log'}: trial {t.name}: the force is constant (no excitation); "
                             "nothing to verify")
    return float(recording.sample_rate_hz)


def _filter_to_verify(model: ModelFile, fs_hz: float, prewarp_hz: float | None,
                      given: DiscreteFilter | None, testbed, include_delay: bool) -> DiscreteFilter:
    """The exported filter given, at the logs' (and the loop's) rate, else the model's at the logs' rate."""
    if given is None:
        return model_filter(model, fs_hz, prewarp_hz=prewarp_hz, include_delay=include_delay)
    if prewarp_hz is not None:
        raise ParameterError("give either a filter or a prewarp frequency, not both (the filter has its own)")
    _check_filter_rate(given, fs_hz, "the logs")
    if testbed is not None:
        _check_filter_rate(given, testbed.loop.rate_hz, "the testbed's loop")
    return given


def _trials(recording) -> tuple[np.ndarray, np.ndarray]:
    """The trials' force and output, (trials, n) each."""
    return np.array([t.force for t in recording.trials]), np.array([t.output for t in recording.trials])


def _compared(model: ModelFile, recording, tf: DiscreteFilter, measured: DiscreteFilter, resolution: float,
              include_delay: bool) -> _Comparison:
    """The paper's Fig. 11 from Welch's H1 (module docstring): the logged output and
    y - lfilter(measured, F) (Eq. 5) at ``resolution``, the other readings by their correction on
    the same estimates, all as position, and the model's Gf and Gf - Ghat there."""
    F, Y = _trials(recording)
    fs = measured.sample_rate_hz
    output_kind = recording.output_kind
    est = welch(F, [Y, cancelled_positions(F, Y, measured)], fs, resolution)
    keep = _excited(est, fs)
    f = est.f_hz[keep]
    readings = model.reduced_chain.readings(model.settled)
    m = np.array([r.multiplier(f) for r in readings])
    cancelled = est.cancelled[0][keep][None, :] - (m - 1.0) * measured.response(f)[None, :]
    position = 1.0 / (2j * np.pi * f) ** {"position": 0, "velocity": 1, "acceleration": 2}[output_kind]
    raw, ceiling = est.raw[keep], est.ceiling()[keep]
    with np.errstate(divide="ignore", invalid="ignore"):  # the ceiling is |X| / (sigma sqrt(ln 2))
        sigma = np.abs(raw * position) / (ceiling * np.sqrt(np.log(2.0)))
    Gf = _device_response(model, tf, f, include_delay)[None, :] / m
    return _Comparison(fs, f, est.estimator, readings, raw * position, cancelled * position[None, :], Gf,
                       Gf - tf.response(f)[None, :], include_delay, est.coherence[keep], ceiling, sigma)


def _excited(est: Averaged, fs_hz: float) -> np.ndarray:
    """The estimates strictly between DC and Nyquist where the force's power is at least
    MIN_INPUT_FRACTION of its peak."""
    assert est.input_power is not None  # welch's
    inside = (est.f_hz > 0) & (est.f_hz < fs_hz / 2)
    power = np.where(inside, est.input_power, 0.0)
    return inside & (power >= MIN_INPUT_FRACTION * power.max())


def _excited_range(recording) -> tuple[float, float]:
    """The lowest and highest frequency where the trials' force has energy: the DFT bins above DC whose
    mean power is at least MIN_INPUT_FRACTION of the largest."""
    F, fs_hz = _trials(recording)[0], float(recording.sample_rate_hz)
    power = np.mean(np.abs(np.fft.rfft(F - F.mean(axis=-1, keepdims=True), axis=-1)[:, 1:]) ** 2, axis=0)
    f = np.fft.rfftfreq(F.shape[-1], 1.0 / fs_hz)[1:]
    excited = f[power >= MIN_INPUT_FRACTION * power.max()]
    return float(excited[0]), float(excited[-1])


def _structural_mode(model: ModelFile) -> tuple[float | None, float | None]:
    """The structural (highest) mode's frequency [Hz] and damping ratio: the full model's, else the
    reduced model's (None, None for a free mass)."""
    if model.full is not None and model.full.modes():
        mode = model.full.modes()[-1]
        return mode.frequency_hz, mode.damping_ratio
    red = model.reduced
    if red is not None and red.stiffness > 0:
        return red.resonance_hz, red.damping_ratio
    return None, None


def _device_response(model: ModelFile, tf: DiscreteFilter, f_hz, include_delay: bool) -> np.ndarray:
    """Gf of :func:`model_responses`, or NaN where the file holds no full model."""
    if model.full is None:
        return np.full(np.shape(f_hz), np.nan + 0j)
    return model_responses(model, tf, f_hz, include_delay=include_delay)[0]


def _band_of_interest(model: ModelFile, fs_hz: float, f_data_hz: tuple[float, float], band_hz,
                      stab: StabilityReport | None) -> _Band:
    """``--band`` if given, else :func:`default_band`'s range over the frequencies with data, its
    estimates with coherence of at least MIN_BAND_COHERENCE."""
    if band_hz is not None:
        return _Band(band_hz, "--band", given=True)
    limits = None if stab is None else [stab.frequency_standard_hz, stab.frequency_cancellation_hz]
    (lo, hi), source = default_band(model, fs_hz, limit_hz=limits, f_data_hz=f_data_hz)
    return _Band((lo, hi), f"{source}, where the coherence is at least {MIN_BAND_COHERENCE:g}", coherent=True)


def _enough_bins(cmp: _Comparison, band: _Band) -> int:
    """At least 3 estimates in the band."""
    f = cmp.f_hz
    n_in = int(band.mask(cmp).sum())
    if n_in < 3:
        lo, hi = band.hz
        coherent = f" with coherence of at least {MIN_BAND_COHERENCE:g}" if band.coherent else ""
        where = f"from {f[0]:.3g} to {f[-1]:.4g} Hz" if f.size else "none"
        raise InputError(
            f"only {n_in} H1 estimate bin(s) with input energy{coherent} lie in the band {lo:g}-{hi:g} Hz "
            f"(bins {where} every {cmp.estimator.resolution_hz:.3g} Hz); widen the band (--band) or excite it"
        )
    return n_in


def _figures(cmp: _Comparison, sel: np.ndarray, band_hz, source: str, has_model: bool) -> tuple[BandFigures, int]:
    """The band's figures under the worse reading (the lowest data median), and that reading's row."""
    nan = float("nan")
    data = attenuation(cmp.data_raw[None, :], cmp.data_cancelled)[:, sel]
    model = attenuation(cmp.model_raw, cmp.model_cancelled)[:, sel]
    data_medians = np.median(data, axis=1)
    model_medians = np.median(model, axis=1) if has_model else np.full(len(cmp.readings), nan)
    worse = int(np.argmin(data_medians))
    readings = tuple(ReadingFigures(r.label(), float(d), float(m))
                     for r, d, m in zip(cmp.readings, data_medians, model_medians, strict=True))
    figures = BandFigures(
        band_hz=(float(band_hz[0]), float(band_hz[1])), source=source,
        model_min=float(np.min(model[worse])) if has_model else nan, model_median=float(model_medians[worse]),
        data_min=float(np.min(data[worse])), data_median=float(data_medians[worse]), n_bins=int(sel.sum()),
        ceiling_median=median_ceiling(cmp.ceiling[sel]), readings=readings,
    )
    return figures, worse


def _fit_band_figures(model: ModelFile, cmp: _Comparison, band: _Band) -> BandFigures | None:
    """The figures over the reduced model's fit band (None: no fit band, or under 3 estimates in it)."""
    try:
        fit_hz, fit_source = fit_band(model, cmp.fs_hz)
    except InputError:  # no fit band and no resonance to centre one on
        return None
    fit_hz = (fit_hz[0], min(fit_hz[1], float(cmp.f_hz[-1])))
    sel = band.mask(cmp, fit_hz) if not band.given else (cmp.f_hz >= fit_hz[0]) & (cmp.f_hz <= fit_hz[1])
    if sel.sum() < 3:
        return None
    return _figures(cmp, sel, fit_hz, fit_source, model.full is not None)[0]


def _result(model: ModelFile, cmp: _Comparison, band: _Band, tf: DiscreteFilter, stab: StabilityReport | None,
            *, n_trials: int) -> VerifyResult:
    """The attenuations summarised over the band (the worse reading's arrays), the fit band and at the
    mode, the warnings, the model on a grid."""
    lo, hi = band.hz
    in_band = band.mask(cmp)
    fb = cmp.f_hz[in_band]
    figures, worse = _figures(cmp, in_band, band.hz, band.source, model.full is not None)
    att_model = attenuation(cmp.model_raw[worse], cmp.model_cancelled[worse])
    att_data = attenuation(cmp.data_raw, cmp.data_cancelled[worse])
    f_mode = model.structural_resonance_hz
    mode_in_band = f_mode is not None and f_mode != 0 and lo <= f_mode <= hi
    grid = np.geomspace(max(cmp.f_hz[0], 0.1), min(cmp.f_hz[-1], cmp.fs_hz / 2 * 0.999), MODEL_GRID_POINTS)
    g_raw = _device_response(model, tf, grid, cmp.include_delay) / cmp.readings[worse].multiplier(grid)
    return VerifyResult(
        band_hz=(float(lo), float(hi)),
        band_source=band.source,
        structural_hz=f_mode,
        f_hz=cmp.f_hz,
        etfe_raw=cmp.data_raw,
        etfe_cancelled=cmp.data_cancelled[worse],
        model_raw=cmp.model_raw[worse],
        model_cancelled=cmp.model_cancelled[worse],
        attenuation_data=att_data,
        attenuation_model=att_model,
        model_min=figures.model_min,
        model_median=figures.model_median,
        data_min=figures.data_min,
        data_median=figures.data_median,
        model_at_mode=_window_median(fb, att_model[in_band], f_mode) if mode_in_band else None,
        data_at_mode=_window_median(fb, att_data[in_band], f_mode) if mode_in_band else None,
        n_band_bins=int(in_band.sum()),
        filter=tf,
        model_f_hz=grid,
        model_raw_grid=g_raw,
        model_cancelled_grid=g_raw - tf.response(grid),
        warnings=tuple(_warnings(model, cmp, worse, in_band, band, stab)),
        stability=stab,
        n_trials=n_trials,
        fit_band=_fit_band_figures(model, cmp, band),
        band_given=band.given,
        estimator=cmp.estimator,
        ceiling_median=figures.ceiling_median,
        readings=figures.readings,
    )


def _warnings(model: ModelFile, cmp: _Comparison, worse: int, in_band: np.ndarray, band: _Band,
              stab: StabilityReport | None) -> list[str]:
    """Where, anywhere in the band, the cancellation (under the reading ``worse``) reverses Eq. 6 or
    amplifies (model, then data), a loop it destabilises, a structural mode outside the band (module
    docstring)."""
    warnings = []
    checks = [("data", cmp.data_raw, cmp.data_cancelled[worse], cmp.cancelled_sigma[in_band])]
    if model.full is None:
        warnings.append(f"{model.source} holds no full model: the model-based figures are not computed")
    else:
        checks.insert(0, ("model", cmp.model_raw[worse], cmp.model_cancelled[worse], np.zeros(int(in_band.sum()))))
    fb = cmp.f_hz[in_band]
    for who, raw, cancelled, sigma in checks:
        # Eq. 6's sign by its consequence: counted where the reversed residual is also above half the
        # motion (below MIN_ATTENUATION), as the fit's verdict counts it
        costly = np.abs(cancelled[in_band]) - 2.0 * sigma > np.abs(raw[in_band]) / MIN_ATTENUATION
        over = frequency_ranges(fb, sign_change(raw[in_band], cancelled[in_band], sigma) & costly)
        if over:
            warnings.append(
                f"{who}: the cancellation over-estimates the response so that Eq. 6 changes sign "
                f"(Re((Gf - Ghat)/Gf) < 0{' beyond 2 sigma' if who == 'data' else ''}) where it costs the "
                f"attenuation (below {MIN_ATTENUATION:g}) at {_describe(over)}"
            )
        att = attenuation(raw, cancelled)[in_band]
        amp = frequency_ranges(fb, att < 1)
        if amp:
            worst = int(np.argmin(att))
            warnings.append(f"{who}: the cancellation amplifies the loop (attenuation < 1) at {_describe(amp)} "
                            f"(down to {att[worst]:.2g}, a {1 / att[worst]:.2g}-fold amplification, at "
                            f"{fb[worst]:.4g} Hz)")
    if stab is not None and np.isfinite(stab.ratio) and stab.ratio < 1:
        warnings.append(
            f"loop: cancellation lowers the largest stable force-feedback gain from "
            f"{stab.lambda_max_standard:.3g} to {stab.lambda_max_cancellation:.3g}"
        )
    f_mode, (lo, hi) = model.structural_resonance_hz, band.hz
    if f_mode is not None and not lo <= f_mode <= hi:
        warnings.append(f"the structural resonance {f_mode:.4g} Hz lies outside the band {lo:.4g}-{hi:.4g} Hz")
    return warnings
