"""What the force did between its samples: held by a DAC (zero-order hold) or band-limited, from the data.

A held command's log measures the ZOH-sampled response, half a sample and more behind the
continuous one a band-limited log measures (:mod:`sysid.sampled`): the wrong assumption moves a
resonance by several per cent. ``given`` wins; a command with NYQUIST_POWER_FRACTION of its power
above 0.4 fs is a digital sequence, held; else band-limited only when the reduced model with a
delay, fitted both ways, shows no held delay, a band-limited one below a quarter sample, and better
held-out prediction by the table's rule. Anything else is held, teleid's convention.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from sysid.chain import Delay
from sysid.errors import FitError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.band import dominant_mode, reduced_band
from sysid.identification.bins import MIN_FIT_BINS, OUTPUT_ORDER, Bins, usable_bins
from sysid.identification.fit import Context, Fit, Solve, Structure, fit_structure
from sysid.identification.heldout import held_out
from sysid.identification.starts import DelayGrid
from sysid.identification.table import MIN_IMPROVEMENT

__all__ = ["NYQUIST_POWER_FRACTION", "IntersampleChoice", "choose_intersample"]

NYQUIST_POWER_FRACTION = 1e-3
TEST_MAX_BINS = 150  # the comparison's fits use at most this many log-spaced bins of the band


@dataclass(frozen=True)
class IntersampleChoice:
    """``intersample`` ("zoh" or "bl") and the reason in words."""

    intersample: str
    reason: str


def choose_intersample(fr: FrequencyResponse, *, given: str | None = None) -> IntersampleChoice:
    """The intersample behaviour of ``fr``'s force (module docstring)."""
    if given is not None:
        return IntersampleChoice(given, "given with --intersample")
    fs = fr.sample_rate_hz
    power = fr.input_power
    high = fr.f_hz > 0.4 * fs
    share = float(power[high].sum() / max(power.sum(), 1e-300))
    if share > NYQUIST_POWER_FRACTION:
        return IntersampleChoice("zoh", f"the force has {100 * share:.2g} % of its power above 0.4 fs: a digital "
                                        "sequence held by a DAC")
    usable = usable_bins(fr)
    try:
        band = reduced_band(fr, usable, dominant_mode(fr, usable)).band_hz
    except FitError:
        return IntersampleChoice("zoh", "too few usable bins to tell; held, teleid's convention")
    mask = usable & (fr.f_hz >= band[0]) & (fr.f_hz <= band[1])
    if mask.sum() < MIN_FIT_BINS:
        return IntersampleChoice("zoh", "too few usable bins to tell; held, teleid's convention")
    held = _fit(fr, mask, "zoh")
    if held is None:
        return IntersampleChoice("zoh", "no reduced fit to compare; held, teleid's convention")
    T = 1.0 / fs
    held_delay = held.chain.delay_s
    if held_delay > 1e-3 * T:
        return IntersampleChoice("zoh", f"a held force explains the phase with a delay of {held_delay * 1e3:.3g} ms")
    limited = _fit(fr, mask, "bl")
    if limited is None:
        return IntersampleChoice("zoh", "no band-limited fit to compare; held, teleid's convention")
    chi_held, chi_bl = held_out(held).chi2, held_out(limited).chi2
    if limited.chain.delay_s < 0.25 * T and chi_bl <= (1.0 - MIN_IMPROVEMENT) * chi_held:
        return IntersampleChoice("bl", f"the response leads what a held force gives (band-limited held-out chi2 "
                                       f"{chi_bl:.3g} against {chi_held:.3g} held, delay "
                                       f"{limited.chain.delay_s / T:.2f} samples)")
    return IntersampleChoice("zoh", "a held force explains the data as well as a band-limited one")


def _fit(fr: FrequencyResponse, mask, intersample: str) -> Fit | None:
    """The reduced model with a delay over the band's bins, the force held or band-limited."""
    structure = Structure.of("reduced", Delay)
    bins = Bins.of(replace(fr, intersample=intersample), None, mask).thinned(TEST_MAX_BINS)
    context = Context(fr.sample_rate_hz, output_order=OUTPUT_ORDER[fr.output_kind], intersample=intersample)
    try:
        return fit_structure(bins, structure, context, DelayGrid(bins, context).reduced_starts(structure, n_keep=1),
                             solve=Solve(max_nfev=60))
    except FitError:
        return None
