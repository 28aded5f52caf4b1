"""Where the exported filter amplifies the fitted device's motion outside the band it was judged on.

``teleid fit`` judges the cancellation model around its mode (the held-out attenuation there, paper
Fig. 11); ``teleid verify --loop`` judges the same filter over the band where the contact loop lives,
from the lowest frequency with data to the loop's crossover. Both verdicts can hold at once: a
filter that attenuates the mode fivefold may amplify the loop near an antiresonance below it, where
Gf - Ghat exceeds Gf (Eq. 6). This module finds those frequencies on the fitted full model, so the
fit's summary can say, before any loop is chosen, what ``verify --loop`` will warn of.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.cancellation.filter_design import export_filter
from sysid.cancellation.verify import attenuation, frequency_ranges, model_responses
from sysid.io.model_file import ModelFile

__all__ = ["Amplification", "amplification_outside"]


@dataclass(frozen=True)
class Amplification:
    """The worst amplification of the full model's motion by the exported filter outside a band.

    Attributes
    ----------
    worst : float
        The smallest attenuation |Gf| / |Gf - Ghat| outside the band (below 1: an amplification by
        1/worst).
    worst_hz : float
        Where it is [Hz].
    ranges_hz : tuple of (float, float)
        The frequency ranges outside the band where the attenuation is below 1 [Hz].
    """

    worst: float
    worst_hz: float
    ranges_hz: tuple[tuple[float, float], ...]


def amplification_outside(model: ModelFile, f_hz, band_hz) -> Amplification | None:
    """Where outside ``band_hz`` the filter ``teleid export`` writes amplifies the full model's motion.

    Parameters
    ----------
    model : ModelFile
        With a full model (None is returned without one: there is no device to judge against) and
        a reduced one.
    f_hz : array_like
        The frequencies to look at [Hz], e.g. the ETFE's bins with data.
    band_hz : (float, float)
        The band the filter was judged on [Hz].

    Returns
    -------
    Amplification or None
        None when the attenuation stays at or above 1 everywhere outside the band.

    Notes
    -----
    A = |Gf| / |Gf - Ghat| with Gf the fitted full model through its drive chain and Ghat the
    exported filter (:func:`sysid.cancellation.verify.model_responses`): the model-based
    attenuation ``teleid verify`` reports, here on the bins outside the band.
    """
    if model.full is None or model.reduced is None:
        return None
    f = np.asarray(f_hz, dtype=float)
    lo, hi = band_hz
    f = f[(f > 0) & ((f < lo) | (f > hi))]
    if f.size == 0:
        return None
    tf = export_filter(model).filter
    f = f[f < tf.sample_rate_hz / 2]
    if f.size == 0:
        return None
    raw, cancelled = model_responses(model, tf, f)
    att = attenuation(raw, cancelled)
    low = att < 1.0
    if not np.any(low):
        return None
    i = int(np.argmin(att))
    return Amplification(float(att[i]), float(f[i]), tuple(frequency_ranges(f, low)))
