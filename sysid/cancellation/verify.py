"""Verifying the cancellation: how much it attenuates the internal loop (paper Sec. 5, Fig. 11; Eq. 6).

Two estimates of the attenuation factor A(f) = |Gf| / |Gf - Ghat|, both in the sampled domain of
the log (rate fs), so that model and data describe the same thing:

Model-based
    (Not computed, with a warning, when MODEL.json holds no full model.)
    Gf is the fitted full model's zero-order-hold response at fs (:func:`sysid.teleoperation.internal_loop.master_zoh_response`:
    the log holds each force sample over a period and samples the position at the period's start)
    and Ghat is the cancellation filter's own (b, a) (:func:`sysid.sampled.filter_response`).
Data-based (as the paper does it)
    For each trial, x_hat = lfilter(b, a, F) with the filter ``teleid export`` writes (the same
    :func:`sysid.cancellation.filter_design.discretize_reduced`), x_mu = x - x_hat (Eq. 5); then the ETFE of x_mu and
    of the raw x with :func:`sysid.identification.etfe.etfe` (same estimator, smoothing and leakage handling as the
    fit), and A = |ETFE(x)| / |ETFE(x_mu)| bin by bin.

Both are summarised over the band of interest (minimum and median over the ETFE's bins in the band,
so both use the same frequencies) and around the structural mode (median over the bins within
+-5 % of it: one bin is noisy, the mode's peak is narrow). Warnings name the frequency ranges
where, inside the band,

* the cancellation over-estimates the response so that Eq. 6 changes sign:
  Re((Gf - Ghat)/Gf) < 0, i.e. the cancelled loop gain points the other way than the plain one;
* the cancellation amplifies the loop: A < 1.

Default band: the reduced model's ``band_hz`` from MODEL.json (the band the fit made it accurate
over), else [2/3, 3/2] times the structural resonance; with a testbed (``--loop``) it is widened to
contain the frequencies where the standard and the cancelled loops reach their stability limit
(the Nyquist locus's negative-real-axis crossings, within +-20 %) — the loop's crossover, where the
paper wants the attenuation. It never extends past 0.95 of Nyquist or past the ETFE's last bin.

Stability (with a testbed): lam_max of the discrete contact loop (:func:`sysid.teleoperation.internal_loop.lambda_max`)
without and with cancellation (the filter discretised at the testbed's loop rate), their ratio,
and the gain and phase margins of both loops at a given lam.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sysid.cancellation.filter_design import discretize_reduced
from sysid.checks import check_band, check_positive
from sysid.errors import InputError, ParameterError
from sysid.io.atomic import json_safe
from sysid.io.model_file import ModelFile
from sysid.sampled import DiscreteFilter

__all__ = [
    "BAND_NYQUIST_FRACTION",
    "CROSSOVER_MARGIN",
    "DEFAULT_BAND_FACTORS",
    "MODEL_GRID_POINTS",
    "MODE_WINDOW",
    "LoopMargins",
    "StabilityReport",
    "VerifyResult",
    "attenuation",
    "cancelled_positions",
    "default_band",
    "frequency_ranges",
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

    def to_dict(self) -> dict:
        """verify's ``stability`` section (infinite margins stay floats until json_safe)."""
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
class VerifyResult:
    """Everything ``teleid verify`` reports and plots (arrays over the ETFE's bins unless noted)."""

    band_hz: tuple[float, float]
    band_source: str
    structural_hz: float | None
    f_hz: np.ndarray
    etfe_raw: np.ndarray  # smoothed ETFE of the logged position [m/N]
    etfe_cancelled: np.ndarray  # smoothed ETFE of x - x_hat [m/N]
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
    extra: dict = field(default_factory=dict)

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
        }
        d = {
            "attenuation": att,
            "warnings": list(self.warnings),
            "filter": {"b": self.filter.b.tolist(), "a": self.filter.a.tolist(),
                       "sample_rate_hz": self.filter.sample_rate_hz, "prewarp_hz": self.filter.prewarp_hz},
            "n_trials": int(self.n_trials),
        }
        if self.stability is not None:
            d["stability"] = self.stability.to_dict()
        d.update(self.extra)
        return json_safe(d)


def attenuation(raw, cancelled) -> np.ndarray:
    """A = |raw| / |cancelled| (inf where the cancellation is perfect)."""
    raw = np.abs(np.asarray(raw))
    cancelled = np.abs(np.asarray(cancelled))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(cancelled > 0, raw / np.where(cancelled > 0, cancelled, 1.0), np.inf)


def cancelled_positions(forces, positions, tf: DiscreteFilter) -> np.ndarray:
    """x_mu = x - lfilter(b, a, F) per trial (Eq. 5 with the exported filter), shape (trials, n)."""
    from scipy.signal import lfilter

    F = np.atleast_2d(np.asarray(forces, dtype=float))
    X = np.atleast_2d(np.asarray(positions, dtype=float))
    return X - lfilter(tf.b, tf.a, F, axis=-1)


def model_responses(model: ModelFile, tf: DiscreteFilter, f_hz) -> tuple[np.ndarray, np.ndarray]:
    """(Gf, Gf - Ghat) at ``f_hz`` in the filter's sampled domain.

    Gf is sampled as the fit sampled it (zero-order hold, or the continuous response for a
    band-limited input) and carries the fitted measurement delay, e^{-j w tau}: it is what the
    logged position shows, from which the filter's prediction is subtracted.
    """
    from sysid.teleoperation.internal_loop import master_zoh_response

    if model.full is None:
        raise InputError(f"{model.source}: holds no full model (section 'full' is null); "
                         "the model-based attenuation needs one")
    f_hz = np.asarray(f_hz, dtype=float)
    if model.intersample == "zoh":
        Gf = master_zoh_response(model.full, f_hz, tf.sample_rate_hz)
    else:
        Gf = model.full.response(f_hz)
    if model.full_delay_s:
        Gf = Gf * np.exp(-2j * np.pi * f_hz * model.full_delay_s)
    return Gf, Gf - tf.response(f_hz)


def sign_change(raw, cancelled) -> np.ndarray:
    """Where Eq. 6 changes sign: Re((Gf - Ghat)/Gf) < 0 (the model over-estimates the response)."""
    raw = np.asarray(raw)
    cancelled = np.asarray(cancelled)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.real(cancelled * np.conj(raw)) < 0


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


def default_band(model: ModelFile, fs_hz: float, *,
                 limit_hz: Sequence[float | None] = ()) -> tuple[tuple[float, float], str]:
    """The band of interest and where it came from (module docstring)."""
    if model.reduced_band_hz is not None:
        lo, hi = model.reduced_band_hz
        source = "reduced model's band_hz"
    else:
        fr = model.structural_resonance_hz
        if fr is None:
            raise InputError(f"{model.source}: no structural resonance to centre the band on; give --band LO HI")
        lo, hi = fr * DEFAULT_BAND_FACTORS[0], fr * DEFAULT_BAND_FACTORS[1]
        source = f"[{DEFAULT_BAND_FACTORS[0]:.3g}, {DEFAULT_BAND_FACTORS[1]:.3g}] x structural resonance"
    widened = False
    for f in limit_hz:
        if f is not None and np.isfinite(f):
            if f / CROSSOVER_MARGIN < lo:
                lo, widened = f / CROSSOVER_MARGIN, True
            if f * CROSSOVER_MARGIN > hi:
                hi, widened = f * CROSSOVER_MARGIN, True
    if widened:
        source += ", widened to the loop's stability-limit frequencies"
    hi = min(hi, BAND_NYQUIST_FRACTION * fs_hz / 2)
    return (float(lo), float(hi)), source


def _check_filter_rate(tf: DiscreteFilter, fs_hz: float, what: str) -> None:
    if abs(tf.sample_rate_hz - fs_hz) > 1e-9 * fs_hz:
        raise InputError(
            f"the filter runs at {tf.sample_rate_hz:g} Hz but {what} at {fs_hz:g} Hz; export it at "
            f"{fs_hz:g} Hz (teleid export --rate {fs_hz:g}) or verify without --filter"
        )


def stability(model: ModelFile, testbed, *, lam: float = 1.0, prewarp_hz: float | None = None,
              f_hz=None, cancellation_filter: DiscreteFilter | None = None) -> tuple[StabilityReport, DiscreteFilter]:
    """lam_max without and with cancellation on ``testbed``'s contact loop, and margins at ``lam``."""
    from sysid.teleoperation.internal_loop import (
        Compensation,
        contact_loop_response,
        default_grid,
        lambda_max_from_response,
        margins,
    )

    if model.full is None or model.reduced is None:
        raise InputError(f"{model.source}: the loop analysis needs both the full and the reduced model")
    lam = check_positive(lam, "lam")
    fs = testbed.loop.rate_hz
    if cancellation_filter is None:
        tf = discretize_reduced(model.reduced, fs, prewarp_hz=prewarp_hz)
    else:
        _check_filter_rate(cancellation_filter, fs, "the testbed's loop")
        tf = cancellation_filter
    if f_hz is None:
        f_hz = default_grid(fs, n=20000)
    L_std = contact_loop_response(model.full, testbed, f_hz)
    L_can = contact_loop_response(model.full, testbed, f_hz, compensation=Compensation(cancel_ba=tf.ba))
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
    )
    return report, tf


def _window_median(f_hz, values, centre_hz) -> float | None:
    if centre_hz is None:
        return None
    sel = np.abs(np.asarray(f_hz) - centre_hz) <= MODE_WINDOW * centre_hz
    if not sel.any():
        return None
    return float(np.median(np.asarray(values)[sel]))


def verify(
    model: ModelFile,
    recording,
    *,
    band_hz=None,
    testbed=None,
    lam: float = 1.0,
    prewarp_hz: float | None = None,
    smooth: int = 5,
    cancellation_filter: DiscreteFilter | None = None,
) -> VerifyResult:
    """Model- and data-based attenuation of the internal loop, with warnings and (optionally) stability.

    Parameters
    ----------
    model : ModelFile
        Needs the reduced model (the filter) and the full model (the model-based figure).
    recording : sysid.io.recording.Recording
        The logs: force [N] in, position [m] out, all trials equally long.
    band_hz : (lo, hi), optional
        Overrides the default band (module docstring); lo < hi < Nyquist.
    testbed : sysid.testbed.Testbed, optional
        Adds the loop analysis (slave, wall, loop rate, delay).
    lam : float
        Force-feedback gain at which margins are reported.
    prewarp_hz : float, optional
        Prewarp of the Tustin map, as given to ``teleid export``.
    smooth : int
        ETFE boxcar width in bins (as ``teleid fit --smooth``).
    cancellation_filter : DiscreteFilter, optional
        An exported filter (``teleid export``, :func:`sysid.io.filter_file.load_filter`) to verify instead
        of discretising the model's reduced model; its rate must be the logs' rate (and the
        testbed's loop rate, with ``testbed``).

    Returns
    -------
    VerifyResult

    Notes
    -----
    A(f) = |Gf(e^{jwT})| / |Gf(e^{jwT}) - Ghat(e^{jwT})| (Eq. 6 over Eq. 1 at equal mu, lam, Gs);
    from data, A = |ETFE(x)| / |ETFE(x - lfilter(b, a, F))|. See the module docstring.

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
    >>> [round(f) for f in result.band_hz], bool(result.data_at_mode > 10)
    ([48, 108], True)
    """
    fs = _checked_logs(model, recording)
    if band_hz is not None:
        band_hz = check_band(band_hz, fs)
    tf = _filter_to_verify(model, fs, prewarp_hz, cancellation_filter, testbed)
    stab = None
    if testbed is not None:
        stab, _ = stability(model, testbed, lam=lam, prewarp_hz=prewarp_hz, cancellation_filter=cancellation_filter)
    cmp = _compared(model, recording, tf, smooth)
    band = _band_of_interest(model, cmp, band_hz, stab)
    return _result(model, cmp, band, tf, stab, n_trials=len(recording.trials))


@dataclass(frozen=True)
class _Band:
    hz: tuple[float, float]
    source: str


@dataclass(frozen=True)
class _Comparison:
    """The ETFE's bins, with the data's and the model's response before and after cancellation."""

    fs_hz: float
    f_hz: np.ndarray
    df_hz: float
    data_raw: np.ndarray  # smoothed ETFE of x
    data_cancelled: np.ndarray  # smoothed ETFE of x - x_hat
    model_raw: np.ndarray  # Gf (NaN without a full model)
    model_cancelled: np.ndarray  # Gf - Ghat


def _checked_logs(model: ModelFile, recording) -> float:
    """The logs' rate, once the model has a filter to verify and the logs are equal-length positions."""
    if model.reduced is None:
        raise InputError(f"{model.source}: holds no reduced model (section 'reduced' is null); nothing to verify")
    if recording.output_kind != "position":
        raise InputError(
            f"{', '.join(recording.sources) or 'log'}: output kind is {recording.output_kind!r}; verify needs "
            "position logs (the cancellation subtracts a predicted position)"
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
                      given: DiscreteFilter | None, testbed) -> DiscreteFilter:
    """The exported filter given, at the logs' (and the loop's) rate, else the model's discretised."""
    if given is None:
        assert model.reduced is not None
        return discretize_reduced(model.reduced, fs_hz, prewarp_hz=prewarp_hz)
    if prewarp_hz is not None:
        raise ParameterError("give either a filter or a prewarp frequency, not both (the filter has its own)")
    _check_filter_rate(given, fs_hz, "the logs")
    if testbed is not None:
        _check_filter_rate(given, testbed.loop.rate_hz, "the testbed's loop")
    return given


def _compared(model: ModelFile, recording, tf: DiscreteFilter, smooth: int) -> _Comparison:
    """The paper's Fig. 11: the ETFE of the logged position and of x - lfilter(b, a, F) (Eq. 5), and
    the model's Gf and Gf - Ghat on the same bins."""
    from sysid.identification.etfe import etfe

    fs = float(recording.sample_rate_hz)
    F = np.array([t.force for t in recording.trials])
    X = np.array([t.output for t in recording.trials])
    try:
        raw = etfe(F, X, fs, smooth=smooth)
        can = etfe(F, cancelled_positions(F, X, tf), fs, smooth=smooth)
    except InputError as exc:
        raise InputError(f"{', '.join(recording.sources) or 'log'}: {exc}") from None
    if not np.array_equal(raw.f_hz, can.f_hz):  # same force, same kept bins; guard anyway
        raise InputError("internal: ETFE bins of the raw and the cancelled positions differ")
    Gf, Gc = _model_curves(model, tf, raw.f_hz)
    return _Comparison(fs, raw.f_hz, raw.df_hz, raw.response, can.response, Gf, Gc)


def _model_curves(model: ModelFile, tf: DiscreteFilter, f_hz) -> tuple[np.ndarray, np.ndarray]:
    """:func:`model_responses`, or NaN where the file holds no full model."""
    if model.full is None:
        nan = np.full(np.shape(f_hz), np.nan + 0j)
        return nan, nan
    return model_responses(model, tf, f_hz)


def _band_of_interest(model: ModelFile, cmp: _Comparison, band_hz, stab: StabilityReport | None) -> _Band:
    """``--band`` if given, else :func:`default_band` up to the ETFE's last bin; at least 3 bins in it."""
    f = cmp.f_hz
    if band_hz is None:
        limits = [] if stab is None else [stab.frequency_standard_hz, stab.frequency_cancellation_hz]
        (lo, hi), source = default_band(model, cmp.fs_hz, limit_hz=limits)
        band = _Band((lo, min(hi, float(f[-1]))), source)
    else:
        band = _Band(band_hz, "--band")
    n_in = int(np.sum((f >= band.hz[0]) & (f <= band.hz[1])))
    if n_in < 3:
        raise InputError(
            f"only {n_in} ETFE bin(s) with input energy lie in the band {band.hz[0]:g}-{band.hz[1]:g} Hz "
            f"(bins from {f[0]:.3g} to {f[-1]:.4g} Hz every {cmp.df_hz:.3g} Hz); widen the band or excite it"
        )
    return band


def _result(model: ModelFile, cmp: _Comparison, band: _Band, tf: DiscreteFilter, stab: StabilityReport | None,
            *, n_trials: int) -> VerifyResult:
    """The attenuations summarised over the band and at the mode, the warnings, the model on a grid."""
    lo, hi = band.hz
    in_band = (cmp.f_hz >= lo) & (cmp.f_hz <= hi)
    fb = cmp.f_hz[in_band]
    att_model = attenuation(cmp.model_raw, cmp.model_cancelled)
    att_data = attenuation(cmp.data_raw, cmp.data_cancelled)
    f_mode = model.structural_resonance_hz
    mode_in_band = f_mode is not None and f_mode != 0 and lo <= f_mode <= hi
    has_model = model.full is not None
    grid = np.geomspace(max(cmp.f_hz[0], 0.1), min(cmp.f_hz[-1], cmp.fs_hz / 2 * 0.999), MODEL_GRID_POINTS)
    g_raw, g_can = _model_curves(model, tf, grid)
    return VerifyResult(
        band_hz=(float(lo), float(hi)),
        band_source=band.source,
        structural_hz=f_mode,
        f_hz=cmp.f_hz,
        etfe_raw=cmp.data_raw,
        etfe_cancelled=cmp.data_cancelled,
        model_raw=cmp.model_raw,
        model_cancelled=cmp.model_cancelled,
        attenuation_data=att_data,
        attenuation_model=att_model,
        model_min=float(np.min(att_model[in_band])) if has_model else float("nan"),
        model_median=float(np.median(att_model[in_band])) if has_model else float("nan"),
        data_min=float(np.min(att_data[in_band])),
        data_median=float(np.median(att_data[in_band])),
        model_at_mode=_window_median(fb, att_model[in_band], f_mode) if mode_in_band else None,
        data_at_mode=_window_median(fb, att_data[in_band], f_mode) if mode_in_band else None,
        n_band_bins=int(in_band.sum()),
        filter=tf,
        model_f_hz=grid,
        model_raw_grid=g_raw,
        model_cancelled_grid=g_can,
        warnings=tuple(_warnings(model, cmp, in_band, band, stab)),
        stability=stab,
        n_trials=n_trials,
    )


def _warnings(model: ModelFile, cmp: _Comparison, in_band: np.ndarray, band: _Band,
              stab: StabilityReport | None) -> list[str]:
    """Where, inside the band, the cancellation reverses Eq. 6 or amplifies (model, then data), a
    loop it destabilises, a structural mode outside the band (module docstring)."""
    warnings = []
    checks = [("data", cmp.data_raw, cmp.data_cancelled)]
    if model.full is None:
        warnings.append(f"{model.source} holds no full model: the model-based figures are not computed")
    else:
        checks.insert(0, ("model", cmp.model_raw, cmp.model_cancelled))
    fb = cmp.f_hz[in_band]
    for who, raw, cancelled in checks:
        over = frequency_ranges(fb, sign_change(raw[in_band], cancelled[in_band]))
        if over:
            warnings.append(
                f"{who}: the cancellation over-estimates the response so that Eq. 6 changes sign "
                f"(Re((Gf - Ghat)/Gf) < 0) at {_describe(over)}"
            )
        amp = frequency_ranges(fb, attenuation(raw, cancelled)[in_band] < 1)
        if amp:
            warnings.append(f"{who}: the cancellation amplifies the loop (attenuation < 1) at {_describe(amp)}")
    if stab is not None and np.isfinite(stab.ratio) and stab.ratio < 1:
        warnings.append(
            f"loop: cancellation lowers the largest stable force-feedback gain from "
            f"{stab.lambda_max_standard:.3g} to {stab.lambda_max_cancellation:.3g}"
        )
    f_mode, (lo, hi) = model.structural_resonance_hz, band.hz
    if f_mode is not None and not lo <= f_mode <= hi:
        warnings.append(f"the structural resonance {f_mode:.4g} Hz lies outside the band {lo:.4g}-{hi:.4g} Hz")
    return warnings
