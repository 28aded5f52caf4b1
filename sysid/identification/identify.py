"""The identification as ``teleid fit`` runs it, one function (:func:`identify`) so that the command,
the tests and a user's script get the same models from the same ETFE: the intersample choice, the
fits' context with the chain's polarity (declared or read from the data), the full model
(unsupported, with its reason, when it cannot be made), then the reduced model; when the reduced
table's second run finds the other sign, the full model is fitted again with it."""

from __future__ import annotations

from dataclasses import dataclass, replace

from sysid.chain import Chain, Delay
from sysid.checks import check_band, check_choice
from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.band import dominant_mode, reduced_band
from sysid.identification.bins import OUTPUT_ORDER, Bins, usable_bins
from sysid.identification.fit import Context
from sysid.identification.full_fit import FullFit, fit_full, unsupported
from sysid.identification.intersample import IntersampleChoice, choose_intersample
from sysid.identification.reduced_fit import ReducedFit, fit_reduced, polarity
from sysid.identification.verdicts import MIN_ATTENUATION

__all__ = ["FitOptions", "Identification", "identify"]


@dataclass(frozen=True)
class FitOptions:
    """What ``teleid fit`` lets the user say (all optional; None: from the data)."""

    model: str = "both"  # "both", "full" or "reduced"
    band_hz: tuple[float, float] | None = None  # the reduced model's band
    full_band_hz: tuple[float, float] | None = None
    delay: bool | None = None  # None: each table leaves the delay free; True: always; False: never
    delay_s: float | None = None  # the device's delay, known (--delay-ms): held fixed
    intersample: str | None = None  # "zoh" or "bl"
    sensor: Chain | None = None  # the sensor's declared factors (--sensor), held fixed
    settled: frozenset = frozenset()  # the SENSOR.json keys --sensor gives
    polarity: int | None = None  # the chain's sign, declared (a negative sensor gain)
    min_attenuation: float = MIN_ATTENUATION  # the cancellation's held-out attenuation for "good"

    def __post_init__(self) -> None:
        check_choice(self.model, ("both", "full", "reduced"), "model")
        if self.delay_s is not None and self.delay is False:
            raise FitError("a known delay (delay_s) and delay=False contradict each other")


@dataclass(frozen=True)
class Identification:
    """The models of one ETFE; ``reduced`` None for ``model="full"``, ``polarity_source`` "declared" or "data"."""

    fr: FrequencyResponse
    intersample: IntersampleChoice
    full: FullFit
    reduced: ReducedFit | None
    context: Context
    polarity_source: str = "data"


def identify(fr: FrequencyResponse, options: FitOptions = FitOptions()) -> Identification:
    """Fit the models ``teleid fit`` writes (module docstring); FitError when the reduced model cannot be
    fitted, or with ``model="full"`` the full model's structure is not supported.

    Examples
    --------
    >>> from sysid.identification.etfe import etfe_from_recording
    >>> from sysid.identification.identify import identify
    >>> from sysid.io.logs import read_log
    >>> result = identify(etfe_from_recording(read_log("data/paper-testbed.h5")))
    >>> result.intersample.intersample, result.full.verdict, result.reduced.verdict
    ('zoh', 'good', 'good')
    >>> round(result.reduced.model.resonance_hz, 1)
    71.9
    """
    for name in ("band_hz", "full_band_hz"):
        if getattr(options, name) is not None:
            check_band(getattr(options, name), fr.sample_rate_hz, name, error=FitError)
    choice = choose_intersample(fr, given=options.intersample)
    fr = replace(fr, intersample=choice.intersample)
    context, source = _context(fr, options)
    delay = None if options.delay_s is not None else options.delay
    full = _full_or_unsupported(fr, context, options, delay)
    if options.model == "full":
        if not full.structure_supported:
            raise FitError(f"the full model is not supported by the data: {full.message}")
        return Identification(fr, choice, full, None, context, source)
    reduced = fit_reduced(fr, context, band=options.band_hz, full=full, delay=delay,
                          min_attenuation=options.min_attenuation)
    if reduced.chain.polarity != context.polarity:  # the reduced table's second run found the other sign
        context = context.with_polarity(reduced.chain.polarity)
        full = _full_or_unsupported(fr, context, options, delay)
    return Identification(fr, choice, full, reduced, context, source)


def _context(fr: FrequencyResponse, options: FitOptions) -> tuple[Context, str]:
    """The fits' context: the log's sampling, the declared sensor and delay, the polarity."""
    fixed = Chain() if options.sensor is None else options.sensor
    if options.delay_s is not None and options.delay_s > 0:
        fixed = fixed.with_factor(Delay(float(options.delay_s), declared=True))
    context = Context(fr.sample_rate_hz, OUTPUT_ORDER[fr.output_kind], fr.intersample, fixed=fixed,
                      delay_known=options.delay_s is not None, settled=frozenset(options.settled))
    if options.polarity is not None:
        return replace(context.with_polarity(options.polarity), polarity_known=True), "declared"
    usable = usable_bins(fr)
    band = reduced_band(fr, usable, dominant_mode(fr, usable)).band_hz if options.band_hz is None else options.band_hz
    try:
        bins = Bins.of(fr, band, usable)
    except FitError:
        return context, "data"
    return context.with_polarity(polarity(bins, context)), "data"


def _full_or_unsupported(fr: FrequencyResponse, context: Context, options: FitOptions, delay) -> FullFit:
    """:func:`fit_full`, or an unsupported FullFit naming why it could not be made."""
    try:
        return fit_full(fr, context, band=options.full_band_hz, delay=delay)
    except FitError as exc:
        if options.full_band_hz is not None:
            raise
        return unsupported((float(fr.f_hz[0]), float(fr.f_hz[-1])), f"the full-model fit failed: {exc}")
