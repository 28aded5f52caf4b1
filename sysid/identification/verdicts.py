"""Quality verdicts: whether a fitted model can be trusted, and why, with the numbers it rests on.

Every model teleid writes carries one of three verdicts (MODEL.json ``quality.verdict``):

``good``
    The structure explains the data within their uncertainty and no alternative explains them
    significantly better.
``poor``
    A model was fitted, but it misses the data by more than their noise, or a larger structure
    explains them significantly better (which one is named): use it knowing that.
``unsupported``
    The data cannot support the model at all (too few usable bins, no coherence, no two-mass
    signature for the full model).

The statistics come from the ETFE with its own 1-sigma error sigma_k: chi_rms = sqrt(chi^2/dof)
(~1 for a structure that explains the data; :class:`sysid.identification.chain_fit.ChainFit`),
its robust twin chi_median, the F statistic of the best alternative structure
(:mod:`sysid.identification.structure_search`) and the median coherence over the band. nrmse does
not separate right from wrong structures (a fit with a delay left out reached 0.024); the misfit
relative to the noise does (measured: correct fits chi 0.49-1.27 on 56 random simulated rigs,
fits with the delay switched off chi >= 9.9 on clean rigs with latency >= 0.2 ms).

The reduced model of a two-mass device is approximate by design (one mode for two), so no chi rule
applies to it; its verdict is the cancellation's (:func:`cancellation_verdict`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "CHI_GOOD",
    "CHI_POOR",
    "MAX_FULL_NRMSE",
    "MIN_ATTENUATION",
    "MIN_COHERENCE",
    "MIN_USABLE_COHERENCE",
    "SIGN_TOLERANCE",
    "Quality",
    "attenuation_at_mode",
    "cancellation_verdict",
    "explains",
    "median_coherence",
    "sign_check",
    "structure_verdict",
]

CHI_GOOD = 2.0  # chi_rms at or below: the structure explains the data


CHI_POOR = 5.0  # chi_rms up to this passes when chi_median <= CHI_GOOD (a few bins with repeated errors)


MIN_COHERENCE = 0.8  # median coherence over the band for a "good" model


MIN_USABLE_COHERENCE = 0.5  # below this median the band carries no information: "unsupported"


MIN_ATTENUATION = 2.0  # the attenuation's lower bound at the mode for a "good" cancellation model


SIGN_TOLERANCE = 0.05  # Re(Ghat/Gf) may exceed 1 by this much (2 sigma) before the sign rule fails


MAX_FULL_NRMSE = 0.3  # a two-mass structure misfitting more than this is refuted for the cancellation


@dataclass(frozen=True)
class Quality:
    """A verdict, its reason in words, and the numbers it rests on (MODEL.json ``quality``)."""

    verdict: str
    reason: str
    numbers: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"verdict": self.verdict, "reason": self.reason, **self.numbers}


def explains(chi_rms: float, chi_median: float) -> bool:
    """chi_rms <= CHI_GOOD, or chi_median <= CHI_GOOD with chi_rms <= CHI_POOR."""
    return bool(chi_rms <= CHI_GOOD or (chi_median <= CHI_GOOD and chi_rms <= CHI_POOR))


def median_coherence(coherence: np.ndarray) -> float | None:
    """The median of the defined coherences (None when none is defined)."""
    c = np.asarray(coherence, dtype=float)
    c = c[np.isfinite(c)]
    return float(np.median(c)) if c.size else None


def sign_check(G_smoothed: np.ndarray, sigma_smoothed: np.ndarray, Ghat: np.ndarray) -> dict:
    """Eq. 6's sign rule checked against the ETFE with its uncertainty.

    The cancelled internal loop keeps the sign of the uncancelled one where
    Re((Gf - Ghat)/Gf) = 1 - Re(Ghat/Gf) > 0. Against the smoothed ETFE, bin k violates the rule
    when Re(Ghat_k/G_k) - 2 sd_k > 1 + SIGN_TOLERANCE, sd_k = |Ghat_k| sigma_k / |G_k|^2 the
    ratio's 1-sigma (the raw ETFE would flag friction's repeatable ripple on the backlash fixture).

    Returns
    -------
    dict
        ``max_re_ratio`` (max Re(Ghat/G)), ``sign_violations`` (the number of violating bins) and
        ``violating`` (their mask).
    """
    ratio = Ghat / G_smoothed
    sd = np.abs(Ghat) * sigma_smoothed / np.abs(G_smoothed) ** 2
    bad = ratio.real - 2 * sd > 1.0 + SIGN_TOLERANCE
    return {"max_re_ratio": float(np.max(ratio.real)), "sign_violations": int(bad.sum()), "violating": bad}


def attenuation_at_mode(f_hz, G, sigma, Ghat, f_res_hz: float, zeta: float) -> tuple[float, float]:
    """(A, A_low) at the mode: the medians over its half-power band f_res (1 +- max(zeta, 0.02))
    of |G| / |G - Ghat| and of the lower bound |G| / (|G - Ghat| + 2 sigma) (the 5 nearest bins
    when fewer than 3 lie in that band)."""
    f = np.asarray(f_hz)
    near = np.abs(f / f_res_hz - 1.0) <= max(zeta, 0.02)
    if near.sum() < 3:
        near = np.zeros(f.size, dtype=bool)
        near[np.argsort(np.abs(f - f_res_hz))[:5]] = True
    err = np.abs(G[near] - Ghat[near])
    return (float(np.median(np.abs(G[near]) / np.maximum(err, 1e-300))),
            float(np.median(np.abs(G[near]) / (err + 2 * sigma[near]))))


def cancellation_verdict(*, full_refuted: str | None, attenuation_low: float, sign_violations: int,
                         coherence: float | None, numbers: dict) -> Quality:
    """The verdict of a reduced model fitted against a two-mass full model.

    "good" when the full model's structure is not refuted (``full_refuted`` is None, else the
    reason it is), the attenuation's lower bound at the mode is at least MIN_ATTENUATION, the sign
    rule holds on the smoothed ETFE (:func:`sign_check`) and the median coherence is at least
    MIN_COHERENCE; "poor" otherwise, the first failing condition as the reason.
    """
    if coherence is not None and coherence < MIN_USABLE_COHERENCE:
        return Quality("unsupported", f"median coherence {coherence:.2f} in the band is below "
                                      f"{MIN_USABLE_COHERENCE}: the output is mostly not explained by the force",
                       numbers)
    if full_refuted is not None:
        return Quality("poor", f"the full model it is constrained by is refuted: {full_refuted}", numbers)
    if attenuation_low < MIN_ATTENUATION:
        return Quality("poor", f"the attenuation at the mode is only {attenuation_low:.2f} at 2 sigma "
                               f"(at least {MIN_ATTENUATION:g} needed)", numbers)
    if sign_violations:
        return Quality("poor", f"Eq. 6's sign rule fails against the ETFE on {sign_violations} bin(s) "
                               f"(Re(Ghat/G) above 1 + {SIGN_TOLERANCE:g} at 2 sigma)", numbers)
    if coherence is not None and coherence < MIN_COHERENCE:
        return Quality("poor", f"median coherence {coherence:.2f} in the band is below {MIN_COHERENCE}", numbers)
    return Quality("good", f"attenuates the mode by at least {attenuation_low:.2f} (2 sigma) without "
                           "reversing Eq. 6's sign on the band", numbers)


def structure_verdict(*, what: str, chi_rms: float, chi_median: float, coherence: float | None,
                      alternative: tuple[str, float] | None, numbers: dict) -> Quality:
    """The verdict of a model that must explain the data: the reduced model of a single-mode
    device, and the full model.

    "good" when it explains them (:func:`explains`), no alternative structure explains them
    significantly better (``alternative``: its label and F statistic) and the median coherence is
    at least MIN_COHERENCE; "unsupported" when the median coherence is below 0.5; else "poor".
    """
    if coherence is not None and coherence < MIN_USABLE_COHERENCE:
        return Quality("unsupported", f"median coherence {coherence:.2f} in the band is below "
                                      f"{MIN_USABLE_COHERENCE}: the output is mostly not explained by the force",
                       numbers)
    if alternative is not None:
        label, F = alternative
        return Quality("poor", f"the {label} structure explains the data significantly better (F = {F:.3g} > 30)",
                       numbers)
    if not explains(chi_rms, chi_median):
        return Quality("poor", f"the {what} misses the data by {chi_rms:.2f} times their uncertainty "
                               f"(chi_rms; at most {CHI_GOOD:g} for a good model): the stated uncertainties "
                               "do not include this model error", numbers)
    if coherence is not None and coherence < MIN_COHERENCE:
        return Quality("poor", f"median coherence {coherence:.2f} in the band is below {MIN_COHERENCE}", numbers)
    return Quality("good", f"explains the data within their uncertainty (chi_rms {chi_rms:.2f})", numbers)
