"""The identification as ``teleid fit`` runs it: the intersample choice, the full model, the reduced model.

One function, :func:`identify`, so that the command, the tests and a user's script get the same
models from the same ETFE:

1. the intersample behaviour of the force, given or from the data
   (:func:`sysid.identification.intersample.choose_intersample`);
2. the full model (:func:`sysid.identification.full_fit.fit_full`), when asked for or as the reduced
   model's reference; a full fit that cannot be made is recorded as unsupported with its reason,
   never an error of the whole identification (the reduced model does not depend on it);
3. the reduced model (:func:`sysid.identification.reduced_fit.fit_reduced`): against the full model
   when its two-mass structure is supported, else the single-mode chain ladder.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from sysid.checks import check_choice
from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.full_fit import FullFit, fit_full
from sysid.identification.intersample import IntersampleChoice, choose_intersample
from sysid.identification.reduced_fit import ReducedFit, fit_reduced
from sysid.identification.verdicts import Quality

__all__ = ["Identification", "identify"]


@dataclass(frozen=True)
class Identification:
    """The models of one ETFE: ``fr`` carries the chosen intersample; ``reduced`` is None for
    ``model="full"``."""

    fr: FrequencyResponse
    intersample: IntersampleChoice
    full: FullFit
    reduced: ReducedFit | None


def identify(fr: FrequencyResponse, *, model: str = "both", band_hz=None, full_band_hz=None,
             delay: bool | None = None, intersample: str | None = None) -> Identification:
    """Fit the models ``teleid fit`` writes (module docstring).

    Parameters
    ----------
    fr : FrequencyResponse
        The ETFE (thinned for fitting: :func:`sysid.identification.etfe.thin_response`).
    model : {"both", "full", "reduced"}
    band_hz, full_band_hz : (lo, hi), optional
        The reduced and the full model's bands (default from the data).
    delay : bool or None
        None: each model gets a delay when the data support it; True: always; False: never.
    intersample : {"zoh", "bl"}, optional
        Given; default chosen from the data.

    Returns
    -------
    Identification

    Raises
    ------
    FitError
        The reduced model cannot be fitted; with ``model="full"``, the full model's structure is
        not supported; a given ``full_band_hz`` cannot be fitted.

    Examples
    --------
    >>> from sysid.identification.etfe import etfe_from_recording
    >>> from sysid.identification.identify import identify
    >>> from sysid.io.logs import read_log
    >>> result = identify(etfe_from_recording(read_log("data/paper-testbed.h5")))
    >>> result.intersample.intersample, result.full.verdict, result.reduced.verdict
    ('zoh', 'good', 'good')
    >>> round(result.reduced.model.resonance_hz, 1)
    72.1
    """
    check_choice(model, ("both", "full", "reduced"), "model")
    choice = choose_intersample(fr, given=intersample)
    if choice.intersample != fr.intersample:
        fr = replace(fr, intersample=choice.intersample)
    full = _full_or_unsupported(fr, full_band_hz, delay)
    if model == "full":
        if not full.structure_supported:
            raise FitError(f"the full model is not supported by the data: {full.message}")
        return Identification(fr, choice, full, None)
    return Identification(fr, choice, full, fit_reduced(fr, band=band_hz, full=full, delay=delay))


def _full_or_unsupported(fr: FrequencyResponse, band_hz, delay: bool | None) -> FullFit:
    """:func:`fit_full`, or an unsupported FullFit naming why it could not be made."""
    try:
        return fit_full(fr, band=band_hz, delay=delay)
    except FitError as exc:
        if band_hz is not None:
            raise
        message = f"the full-model fit failed: {exc}"
        return FullFit(model=None, uncertainties={}, band_hz=(float(fr.f_hz[0]), float(fr.f_hz[-1])),
                       nrmse=float("nan"), supported=False, message=message, quality=Quality("unsupported", message))
