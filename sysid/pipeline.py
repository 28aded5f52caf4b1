"""``teleid fit``'s work between reading the logs and writing MODEL.json, as library calls.

:func:`estimate` is the frequency response of a recording (the ETFE, refused when it leaves no
spread to estimate); :func:`fit_models` fits both models to it (:func:`sysid.identification.identify.identify`
on its thinned bins) and, given a loop, tunes the reduced model for it
(:func:`sysid.cancellation.loop_tuning.tune_reduced_for_loop`); :func:`amplification` says where the
filter export writes amplifies the fitted device outside the band its verdict judged.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sysid.errors import FitError, InputError

__all__ = ["LoopTuning", "amplification", "estimate", "fit_models"]


def estimate(recording, *, where: str = "log", **options):
    """The ETFE of ``recording`` (:func:`sysid.identification.etfe.etfe_from_recording` with
    ``options``); InputError, naming ``where``, when the records leave no spread to estimate."""
    from sysid.identification.etfe import etfe_from_recording

    fr = etfe_from_recording(recording, **options)
    if fr.n_trials * fr.smooth_bins < 2:
        raise InputError(
            f"{where}: too few records to average: {fr.n_trials} trial(s) of a non-periodic excitation with "
            f"--smooth {fr.smooth_bins} leave no spread to estimate (record at least 2 trials or smooth)"
        )
    return fr


@dataclass(frozen=True)
class LoopTuning:
    """``teleid fit --loop``: the testbed whose contact loop the reduced model is tuned for, its
    file's name (for MODEL.json) and the Tustin prewarp of the filter export will make."""

    testbed: object
    path: str
    prewarp_hz: float | None = None


def fit_models(fr, options, *, loop: LoopTuning | None = None, where: str = "log"):
    """Both models of ``fr`` (:class:`sysid.identification.identify.Identification`), the reduced one
    tuned for ``loop`` when given; FitError names ``where``. The fits see at most ~2000 log-spaced
    bin groups (:func:`sysid.identification.etfe.thin_response`): their cost does not grow with the
    record's length."""
    from sysid.identification.etfe import thin_response
    from sysid.identification.identify import identify

    try:
        result = identify(thin_response(fr), options)
        if result.reduced is not None and loop is not None:
            if not result.full.structure_supported:
                raise FitError(f"--loop needs a full model whose structure the data support: {result.full.message}")
            from sysid.cancellation.loop_tuning import tune_reduced_for_loop

            result = replace(result, reduced=tune_reduced_for_loop(result.reduced, result.full, loop.testbed,
                                                                   testbed_path=loop.path, prewarp_hz=loop.prewarp_hz,
                                                                   data=result.fr))
    except FitError as exc:
        raise FitError(f"{where}: {exc}") from None
    return result


def amplification(doc: dict, fr, source: str):
    """Where the filter export writes from MODEL.json ``doc`` amplifies its fitted full model outside
    the band the reduced verdict judged (:func:`sysid.cancellation.amplification.amplification_outside`),
    over the ETFE's bins with coherence of at least 0.5 (those verify's band is taken from); None
    without both models."""
    reduced = doc.get("reduced") or {}
    band = (reduced.get("heldout") or {}).get("band_hz")
    if doc.get("full") is None or band is None:
        return None
    from sysid.cancellation.amplification import amplification_outside
    from sysid.io.model_file import model_from_dict

    with np.errstate(invalid="ignore"):
        keep = ~(np.asarray(fr.coherence, dtype=float) < 0.5)
    return amplification_outside(model_from_dict(doc, source=source), np.asarray(fr.f_hz)[keep], band)
