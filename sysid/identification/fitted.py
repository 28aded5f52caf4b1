"""The chain a search chose, as both models report it: its factors, their 1-sigma, what sits at a
bound, whether the delay was detected, and what else was tried."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sysid.identification.chain_fit import FACTORS, ChainFit, at_bound
from sysid.models import MeasurementChain

__all__ = ["FittedChain", "fitted_chain"]


@dataclass(frozen=True)
class FittedChain:
    """The measurement chain of a fitted model.

    Attributes
    ----------
    chain : MeasurementChain
        The fitted factors with the declared ones.
    structure : str
        The fitted structure's label ("reduced+delay+pole", ...).
    uncertainties : dict
        1-sigma of each fitted chain parameter in its own unit (``delay_s`` [s], ``drive_pole_hz``,
        ``drive_rolloff_hz``, ``highpass_hz``, ``lowpass_hz``, ``antiresonance_hz`` [Hz], the damping
        ratios); a parameter at a bound has none (it is in ``at_bound``).
    at_bound : dict
        name -> (``"lower"`` or ``"upper"``, the bound): parameters the data pushed to a bound.
    delay_detected : bool
        The delay was added because held-out records showed it (not imposed) and exceeds 3 sigma.
    alternative : (label, held-out chi2, the chosen one's) or None
        A structure the options excluded that predicts held-out records better.
    tried : dict
        Every structure fitted, label -> its held-out chi2.
    """

    chain: MeasurementChain
    structure: str
    uncertainties: dict = field(default_factory=dict)
    at_bound: dict = field(default_factory=dict)
    delay_detected: bool = False
    alternative: tuple[str, float, float] | None = None
    tried: dict = field(default_factory=dict)

    @property
    def delay_uncertainty_s(self) -> float | None:
        return self.uncertainties.get("delay_s")

    @property
    def drive_pole_uncertainty_hz(self) -> float | None:
        return self.uncertainties.get("drive_pole_hz")


def fitted_chain(fit: ChainFit, found, cov: np.ndarray, delay: bool | None) -> FittedChain:
    """The :class:`FittedChain` of the final ``fit`` of search ``found`` (None: no search), with the
    covariance ``cov`` of its theta; ``delay`` is the delay option of the search (None: from the data)."""
    bound = at_bound(fit)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    out = {}
    for name, i in fit.structure.index().items():
        for k, pname in enumerate(FACTORS[name][0]):
            key = pname.removeprefix("log ")
            if key in bound:
                continue
            value = fit.theta[i + k]
            out[key] = float(sd[i + k]) if not pname.startswith("log ") else float(np.exp(value) * sd[i + k])
    chain = fit.chain
    detected = bool(fit.structure.delay and delay is None and "delay_s" in out and chain.delay_s > 3 * out["delay_s"])
    alternative, tried = None, {}
    if found is not None:
        alt = found.better_alternative()
        if alt is not None:
            alternative = (alt.structure.label(), alt.heldout.chi2, found.chosen.heldout.chi2)
        tried = found.record()
    return FittedChain(chain=chain, structure=fit.structure.label(), uncertainties=out, at_bound=bound,
                       delay_detected=detected, alternative=alternative, tried=tried)
