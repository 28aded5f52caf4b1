"""Quality verdicts: whether a fitted model can be trusted, why, and the numbers it rests on.

``good``: the model predicts records it was not fitted to as its rule asks and no excluded
structure predicts them better; ``poor``: fitted but not good; ``unsupported``: the data cannot
carry it. The rules judge held-out prediction, not the misfit against the trials' spread, which
leaves out every error common to all trials and which every model misses at a high SNR.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["MAX_SYSTEMATIC", "MIN_ATTENUATION", "MIN_COHERENCE", "MIN_USABLE_COHERENCE", "Quality",
           "cancellation_verdict", "median_coherence", "model_verdict", "sign_check"]

MIN_COHERENCE = 0.8  # median coherence over the band for a "good" model
MIN_USABLE_COHERENCE = 0.5  # below this median the band carries no information: "unsupported"
MIN_ATTENUATION = 2.0  # the cancellation's held-out attenuation around the mode, by default
MAX_SYSTEMATIC = 0.05  # a good full model's held-out relative error beyond the noise (rho)


@dataclass(frozen=True)
class Quality:
    """A verdict, its reason in words, and the numbers it rests on (MODEL.json ``quality``)."""

    verdict: str
    reason: str
    numbers: dict = field(default_factory=dict)


def median_coherence(coherence: np.ndarray) -> float | None:
    """The median of the defined coherences (None when none is defined)."""
    c = np.asarray(coherence, dtype=float)
    c = c[np.isfinite(c)]
    return float(np.median(c)) if c.size else None


def sign_check(G_smoothed: np.ndarray, sigma_smoothed: np.ndarray, Ghat: np.ndarray,
               min_attenuation: float = MIN_ATTENUATION) -> dict:
    """Eq. 6's sign rule where an over-estimate costs (a small one still attenuates: 5 % over, 20 times):
    bin k violates it where Re(Ghat_k/G_k) > 1 and |1 - Ghat_k/G_k| - 2 sd_k > 1/``min_attenuation``,
    sd_k = |Ghat_k| sigma_k / |G_k|^2, ``Ghat`` smoothed as the ETFE was. Returns ``max_re_ratio``,
    ``sign_violations`` (a count) and ``violating`` (the mask)."""
    ratio = Ghat / G_smoothed
    sd = np.abs(Ghat) * sigma_smoothed / np.abs(G_smoothed) ** 2
    bad = (ratio.real > 1.0) & (np.abs(1.0 - ratio) - 2 * sd > 1.0 / min_attenuation)
    return {"max_re_ratio": float(np.max(ratio.real)), "sign_violations": int(bad.sum()), "violating": bad}


def _unusable(coherence: float | None, numbers: dict) -> Quality | None:
    if coherence is not None and coherence < MIN_USABLE_COHERENCE:
        return Quality("unsupported", f"median coherence {coherence:.2f} in the band is below "
                                      f"{MIN_USABLE_COHERENCE}: the output is mostly not explained by the force",
                       numbers)
    return None


def _alternative_words(alternative: tuple[str, float, float] | None) -> str | None:
    if alternative is None:
        return None
    label, chi2_alt, chi2 = alternative
    return (f"the {label} structure, which the options excluded, predicts held-out records better "
            f"(held-out chi2 {chi2_alt:.3g} against {chi2:.3g})")


def cancellation_verdict(*, heldout, min_attenuation: float = MIN_ATTENUATION, sign_violations: int,
                         coherence: float | None, alternative: tuple[str, float, float] | None, numbers: dict,
                         outside: str | None = None) -> Quality:
    """The verdict of a cancellation model, judged as the filter that runs: "good" when records were held
    out, the filter attenuates their motion around the mode by ``min_attenuation`` under the worse
    reading of the chain's split, Eq. 6's sign rule holds there, no excluded structure predicts better
    (``alternative``: label, its held-out chi2, the model's) and the median coherence is MIN_COHERENCE;
    else "poor", the first failing condition the reason. ``outside``: the mode lies outside the band's data."""
    unusable = _unusable(coherence, numbers)
    if unusable is not None:
        return unusable
    if outside is not None:
        return Quality("poor", outside, numbers)
    attenuation, reading = heldout.attenuation, heldout.worse_reading
    under = "" if reading == "as fitted" else f" under the worse reading of the chain's split ({reading})"
    if heldout.method == "in-sample":
        return Quality("poor", f"nothing was held out: one record, which could not be split into halves that "
                               f"excite the same bins (in-sample attenuation {attenuation:.3g}{under}); record "
                               "two or more trials", numbers)
    if not np.isfinite(attenuation) or attenuation < min_attenuation:
        return Quality("poor", f"the filter attenuates the motion of held-out records around the mode by only "
                               f"{attenuation:.3g}{under} (at least {min_attenuation:g} needed)", numbers)
    if sign_violations:
        return Quality("poor", f"Eq. 6's sign rule fails against the ETFE around the mode on {sign_violations} "
                               f"bin(s): the model over-estimates the response there so far (beyond 2 sigma) that "
                               f"the attenuation falls below {min_attenuation:g}", numbers)
    words = _alternative_words(alternative)
    if words is not None:
        return Quality("poor", words, numbers)
    if coherence is not None and coherence < MIN_COHERENCE:
        return Quality("poor", f"median coherence {coherence:.2f} in the band is below {MIN_COHERENCE}", numbers)
    return Quality("good", f"the filter attenuates the motion of held-out records around the mode by "
                           f"{attenuation:.3g}{under}, its over-estimates nowhere costing that", numbers)


def model_verdict(*, what: str, systematic: float, method: str, coherence: float | None,
                  alternative: tuple[str, float, float] | None, numbers: dict) -> Quality:
    """The full model's verdict: "good" when its held-out error beyond the noise is at most MAX_SYSTEMATIC
    and nothing excluded predicts better at MIN_COHERENCE; "unsupported" at low coherence; else "poor"."""
    unusable = _unusable(coherence, numbers)
    if unusable is not None:
        return unusable
    words = _alternative_words(alternative)
    if words is not None:
        return Quality("poor", words, numbers)
    if method == "in-sample":
        return Quality("poor", f"nothing was held out (one record; in-sample error {100 * systematic:.3g} % "
                               "beyond its noise): record two or more trials", numbers)
    held = "held-out records"
    if not systematic <= MAX_SYSTEMATIC:
        return Quality("poor", f"the {what} misses {held} by {100 * systematic:.3g} % beyond their noise "
                               f"(at most {100 * MAX_SYSTEMATIC:g} % for a good model): the stated uncertainties "
                               "do not include this model error", numbers)
    if coherence is not None and coherence < MIN_COHERENCE:
        return Quality("poor", f"median coherence {coherence:.2f} in the band is below {MIN_COHERENCE}", numbers)
    return Quality("good", f"predicts {held} within {100 * systematic:.2g} % beyond their noise", numbers)
