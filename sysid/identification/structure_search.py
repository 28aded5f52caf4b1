"""Which factors the data support: one search for both models, one rule to choose.

A search starts from the smallest structure (the plant alone, or with a delay when one is
imposed) and climbs a ladder of factors, cheap ones first (:data:`REDUCED_RUNGS`,
:data:`FULL_RUNGS`): delay, the sensor's high-pass (order 2, then 1), drive pole, the drive's
roll-off, the sensor's low-pass (only beside its device twin, :class:`Rung`), and for the
cancellation model its antiresonance. Each rung fits the structure chosen so far with that factor
added, started from the chosen fit with the factor nearly inactive and, when that does not win,
from the rung's own start closest to the data (for the delay rung, from every minimum of the delay
grid). The rung is kept when the larger structure predicts held-out records better
(:mod:`sysid.identification.heldout`):

    chi2_ho(bigger) <= (1 - MIN_IMPROVEMENT) chi2_ho(chosen),

the one choice rule of both models (5 %: a factor must explain a twentieth of what the smaller
structure leaves, on records the fit did not see). Whenever a rung is kept the ladder is climbed
again from its cheapest rung, on the structure just reached (one factor can hide another: a missing
drive pole hides an AC coupling, and a factor tried too early would be mimicked by a later one),
each rung tried once on each structure, until no rung is kept. The search
stops as soon as the chosen structure predicts held-out records to their noise
(chi2_ho <= 1/(1 - MIN_IMPROVEMENT): no larger structure could then improve on it by the rule).
When the ladder stalls above the noise, the structure with every factor it left out is tried too
(factors that help only together). Last, each factor of the chosen structure is taken out again,
by the same rule, when the structure without it predicts as well (a factor taken on early can be
made redundant by a later one).

Factors the user declared (``teleid fit --sensor``, ``--delay-ms``) are in the :class:`Context`
and never fitted. A factor the user excluded (``--no-delay``) is still fitted, as an
*alternative*: it cannot be chosen, but the verdict names it when it predicts better.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sysid.errors import FitError
from sysid.identification.chain_fit import (
    FACTORS,
    ChainData,
    ChainFit,
    Context,
    Structure,
    by_initial_cost,
    fit_structure,
    leak_start,
)
from sysid.identification.heldout import HeldOut, held_out

__all__ = ["FULL_RUNGS", "MIN_IMPROVEMENT", "REDUCED_RUNGS", "Rung", "Scored", "Search", "SearchPlan", "applicable",
           "better", "extended", "noise_floor", "search", "shrunk", "to_the_noise"]

MIN_IMPROVEMENT = 0.05


RUNG_MAX_NFEV = 60  # a rung started from the chosen fit converges in fewer when its factor helps


SEARCH_TOL = 1e-5  # the search's fits: its held-out comparisons need far less than the final fit's precision


@dataclass(frozen=True, eq=True)
class Rung:
    """One factor the ladder tries, with its variants (the orders of a sensor filter), best kept.

    ``twins`` pairs an order with the device factor whose response it shares (a sensor's first-order
    low-pass is a drive pole; its Butterworth pair a roll-off at damping 0.707): the data cannot tell
    them apart, and the filter carries the device's but not the sensor's, so that order is tried only
    on a structure that already has its twin. The first such lag the data show is the device's (the
    exported filter carries it); a second can be the sensor's, or the user declares it (--sensor)."""

    factor: str
    orders: tuple[int, ...] = (1,)
    twins: tuple[tuple[int, str], ...] = ()

    def structures(self, chosen: Structure) -> list[Structure]:
        """``chosen`` with the factor added at each order, or, when it has the factor, at its other
        orders (an order taken while other factors were missing is reconsidered once they are in)."""
        present = getattr(chosen, self.factor)
        twins = dict(self.twins)
        return [chosen.plus(self.factor, order) for order in self.orders
                if (not present or order != present) and (order not in twins or getattr(chosen, twins[order]))]

    def twin(self, structure: Structure) -> str | None:
        """The device factor ``structure``'s order of this factor shares its response with (None: none)."""
        return dict(self.twins).get(getattr(structure, self.factor))


LOWPASS = Rung("lowpass", (2, 1), twins=((1, "pole"), (2, "rolloff")))


REDUCED_RUNGS = (Rung("delay"), Rung("highpass", (2, 1)), Rung("pole"), Rung("rolloff"), LOWPASS,
                 Rung("antiresonance"))


FULL_RUNGS = (Rung("delay"), Rung("highpass", (2, 1)), Rung("pole"), Rung("rolloff"), LOWPASS)


def applicable(rungs: Sequence[Rung], context: Context, delay: bool | None) -> list[Rung]:
    """The rungs a search on ``context`` climbs: no delay rung when the delay is imposed (``delay``
    True) or declared, no sensor high-pass on a position sensor, none of what the context declares."""
    fixed_delay = delay is True or context.delay_known
    return [r for r in rungs
            if not (r.factor == "delay" and fixed_delay)
            and not (r.factor == "highpass" and (context.output_order == 0 or context.sensor.highpass_hz is not None))
            and not (r.factor == "lowpass" and context.sensor.lowpass_hz is not None)]


@dataclass(frozen=True)
class SearchPlan:
    """What one search tries: the first structure, the rungs, which factors may be chosen, how each
    structure is started and fitted.

    Attributes
    ----------
    first : Structure
    rungs : sequence of Rung
    excluded : frozenset of str
        Factors fitted only as alternatives (never chosen).
    starts : callable (structure, chosen fit or None) -> list of theta
        The rung's own starts besides the chosen fit extended.
    fit_options : dict
        Keyword arguments of :func:`sysid.identification.chain_fit.fit_structure`.
    hopeless : callable (chosen, factors tried) -> bool, optional
        When true the search stops where it is (the model cannot be supported whatever else it
        carries, and its verdict will say so).
    """

    first: Structure
    rungs: Sequence[Rung]
    starts: Callable[[Structure, ChainFit | None], list]
    excluded: frozenset = frozenset()
    fit_options: dict = field(default_factory=dict)
    hopeless: Callable[[Scored, frozenset], bool] | None = None


@dataclass(frozen=True)
class Scored:
    """A fit with its held-out figures."""

    fit: ChainFit
    heldout: HeldOut
    eligible: bool

    @property
    def structure(self) -> Structure:
        return self.fit.structure


@dataclass(frozen=True)
class Search:
    """The fits made (in ladder order) and the one chosen."""

    chosen: Scored
    tried: tuple[Scored, ...]

    def better_alternative(self) -> Scored | None:
        """The ineligible fit that predicts held-out records better than the chosen one by the rule
        (the best such), None when there is none."""
        alternatives = [s for s in self.tried if not s.eligible and better(s, self.chosen)]
        return min(alternatives, key=lambda s: s.heldout.chi2, default=None)

    def record(self) -> dict:
        """structure label -> its held-out chi2, for the record (MODEL.json ``quality.tried``)."""
        return {s.structure.label(): s.heldout.chi2 for s in self.tried}


def better(big: Scored, small: Scored) -> bool:
    """The one choice rule: ``big`` predicts held-out records at least MIN_IMPROVEMENT better."""
    return big.heldout.chi2 <= (1.0 - MIN_IMPROVEMENT) * small.heldout.chi2


def search(data: ChainData, context: Context, plan: SearchPlan) -> Search:
    """Climb ``plan``'s ladder on ``data`` and choose (module docstring).

    Raises
    ------
    FitError
        The first structure cannot be fitted from any start.
    """
    chosen = _scored(data, context, plan, plan.first, None)
    if chosen is None:
        raise FitError(f"the {plan.first.label()} fit did not converge from any starting point")
    tried = [chosen]
    tried_on: dict[Rung, Structure] = {}  # the structure each rung was last tried on
    climbing = True
    while climbing and not to_the_noise(chosen):
        climbing = False
        for rung in plan.rungs:
            structures = rung.structures(chosen.structure)
            if not structures or tried_on.get(rung) == chosen.structure:
                continue
            tried_on[rung] = chosen.structure
            candidates = [s for s in (_scored(data, context, plan, st, chosen) for st in structures) if s is not None]
            tried += candidates
            best = min(candidates, key=lambda s: s.heldout.chi2, default=None)
            if best is not None and best.eligible and better(best, chosen):
                chosen, climbing = best, True
                break  # the ladder again from its cheapest rung, on the structure just reached
        if plan.hopeless is not None and plan.hopeless(chosen, frozenset(r.factor for r in tried_on)):
            return Search(chosen=chosen, tried=tuple(tried))
    if not to_the_noise(chosen):
        chosen = _everything(data, context, plan, chosen, tried)
    return _pruned(data, context, plan, chosen, tried)


def _everything(data: ChainData, context: Context, plan: SearchPlan, chosen: Scored, tried: list) -> Scored:
    """When the ladder stalls above the noise, the chosen structure with every factor it left out
    (factors that help only together: a drive pole, a roll-off and the delay trading their lags),
    each sensor filter at the order that predicted best on its own rung; kept when better by the
    rule, then pruned."""
    missing = [r for r in plan.rungs if not getattr(chosen.structure, r.factor)]
    if not missing:
        return chosen
    bigger = chosen.structure
    for rung in missing:
        bigger = bigger.plus(rung.factor, _best_order(rung, tried))
    if len(missing) == 1:
        return chosen  # that is the last rung, already tried on the chosen structure
    candidate = _scored(data, context, plan, bigger, chosen)
    if candidate is None:
        return chosen
    tried.append(candidate)
    return candidate if candidate.eligible and better(candidate, chosen) else chosen


def _best_order(rung: Rung, tried: list) -> int:
    """The order of ``rung``'s factor whose fits predicted held-out records best (its first order
    when none was fitted)."""
    if len(rung.orders) == 1:
        return rung.orders[0]
    scores = {order: min((s.heldout.chi2 for s in tried if getattr(s.structure, rung.factor) == order),
                         default=np.inf) for order in rung.orders}
    return min(rung.orders, key=lambda order: scores[order])


def noise_floor(heldout: HeldOut) -> float:
    """The held-out chi2 of a model without error: the non-parametric prediction's less the other
    records' own noise, R/(R - 1) of it; at most 1."""
    if heldout.n_records >= 2 and np.isfinite(heldout.chi2_ceiling):
        return min(1.0, heldout.chi2_ceiling * (heldout.n_records - 1) / heldout.n_records)
    return 1.0


def to_the_noise(chosen: Scored) -> bool:
    """Held-out records predicted to their noise (:func:`noise_floor`): no larger structure can be
    better by the rule."""
    return chosen.heldout.chi2 <= noise_floor(chosen.heldout) / (1.0 - MIN_IMPROVEMENT)


def _pruned(data: ChainData, context: Context, plan: SearchPlan, chosen: Scored, tried: list) -> Search:
    """The chosen structure without each factor a later one made redundant (a roll-off taken on while
    the AC coupling was missing): a factor is dropped when the structure with it is no longer better
    than the one without it by the rule, each removal refitted from the chosen solution."""
    removed = True
    while removed:
        removed = False
        twins = {r.twin(chosen.structure) for r in plan.rungs if getattr(chosen.structure, r.factor)}
        for name in chosen.structure.factors():
            if name in plan.first.factors() or name in twins:
                continue  # imposed (a delay asked for), or the device's twin of a sensor filter kept
            smaller = chosen.structure.minus(name)
            try:  # from a start next to its minimum when the factor was redundant: it converges fast
                fit = fit_structure(data, smaller, context, [shrunk(chosen.fit, smaller)],
                                    **{**plan.fit_options, "max_nfev": RUNG_MAX_NFEV // 2, "tol": SEARCH_TOL})
            except FitError:
                continue
            candidate = Scored(fit, held_out(fit), not (set(smaller.factors()) & plan.excluded))
            tried.append(candidate)
            if candidate.eligible and not better(chosen, candidate):
                chosen, removed = candidate, True
                break
    return Search(chosen=chosen, tried=tuple(tried))


def shrunk(fit: ChainFit, structure: Structure) -> np.ndarray:
    """A start for ``structure`` (``fit``'s with factors removed) from ``fit``: its parameters, the
    delay lengthened by the low-frequency lag of a removed pole, roll-off or low-pass (the inverse of
    :func:`extended`)."""
    old = fit.structure
    p, idx = np.asarray(fit.theta, dtype=float), old.index()
    lag = 0.0
    for name in set(old.factors()) - set(structure.factors()):
        i = idx[name]
        if name == "pole":
            lag += 1.0 / (2 * np.pi * np.exp(p[i]))
        elif name == "rolloff":
            lag += 2 * np.exp(p[i + 1]) / (2 * np.pi * np.exp(p[i]))
        elif name == "lowpass":
            lag += (np.sqrt(2.0) if old.lowpass == 2 else 1.0) / (2 * np.pi * np.exp(p[i]))
    theta = list(p[: old.n_plant])
    for name in structure.factors():
        n = len(FACTORS[name][0])
        values = list(p[idx[name]:idx[name] + n])
        if name == "delay":
            values = [values[0] + lag]
        theta += values
    return np.array(theta, dtype=float)


def _scored(data: ChainData, context: Context, plan: SearchPlan, structure: Structure,
            chosen: Scored | None) -> Scored | None:
    """``structure`` fitted and scored: from the chosen fit extended first, and from the rung's own
    starts only when that does not already beat the chosen fit by the rule (a factor that helps
    from next to the chosen solution has been found; one that does not may need its own corner).
    A rung's fits stop at RUNG_MAX_NFEV evaluations; the one kept is converged before later rungs
    compensate for where it stopped."""
    eligible = not (set(structure.factors()) & plan.excluded)
    if chosen is None:
        return _fit_scored(data, context, plan, structure, plan.starts(structure, None), eligible)
    first = _fit_scored(data, context, plan, structure, [extended(chosen.fit, structure)], eligible,
                        max_nfev=RUNG_MAX_NFEV)
    if first is None or not better(first, chosen):
        # the delay grid's minima are distinct delays, each fitted; another factor's corners, the
        # one that starts closest
        grid = "delay" in set(structure.factors()) - set(chosen.structure.factors())
        found = _fit_scored(data, context, plan, structure, plan.starts(structure, chosen.fit), eligible,
                            max_nfev=RUNG_MAX_NFEV, closest=not grid)
        first = min((s for s in (first, found) if s is not None), key=lambda s: s.heldout.chi2, default=None)
    if first is None or first.fit.converged or not better(first, chosen):
        return first
    polished = _fit_scored(data, context, plan, structure, [first.fit.theta], eligible)
    return polished if polished is not None and polished.heldout.chi2 < first.heldout.chi2 else first


def _fit_scored(data: ChainData, context: Context, plan: SearchPlan, structure: Structure, starts: list,
                eligible: bool, max_nfev: int | None = None, closest: bool = False) -> Scored | None:
    """``structure`` fitted from ``starts`` (``closest``: from the one with the lowest cost only)
    and scored; None when no start converges."""
    if not starts:
        return None
    options = {**plan.fit_options, "tol": SEARCH_TOL, **({} if max_nfev is None else {"max_nfev": max_nfev})}
    if closest:
        starts = by_initial_cost(data, structure, context, starts, weights=options.get("weights", "sigma"))[:1]
    try:
        fit = fit_structure(data, structure, context, starts, **options)
    except FitError:
        return None
    return Scored(fit, held_out(fit), eligible)


INACTIVE = {"pole": 100.0, "rolloff": 10.0, "lowpass": 10.0}  # a new factor starts this far above the band


def extended(fit: ChainFit, structure: Structure, **start_hz: float) -> np.ndarray:
    """A start for ``structure`` (``fit``'s with factors added) from ``fit``, its new factors nearly
    inactive, or at the corners ``start_hz`` gives.

    A new drive pole p starts a hundred times above the band with the delay shortened by its
    low-frequency lag 1/(2 pi p) (a pole's phase is -w/p + O(w^3), its magnitude 1 - (w/p)^2/2,
    so the start's response is the fit's to 5e-5); a roll-off or sensor low-pass ten times above
    the band, the delay shortened by its lag 2 zeta/(2 pi f) (Butterworth: sqrt(2)/(2 pi f); order 1:
    1/(2 pi f)); a sensor high-pass ten times below the band; an antiresonance at the band's lower
    edge (``start_hz``'s, as a ratio to the mode), damping 0.707.
    """
    old = fit.structure
    f_lo, f_hi = fit.data.band_hz
    p_old, i_old = np.asarray(fit.theta, dtype=float), old.index()
    theta = list(p_old[: old.n_plant])
    lag = 0.0
    values: dict[str, list[float]] = {}
    for name in structure.factors():
        if name in i_old:
            n = len(FACTORS[name][0])
            values[name] = list(p_old[i_old[name]:i_old[name] + n])
            continue
        corner = start_hz.get(name)
        if name == "delay":
            values[name] = [0.0]
        elif name == "pole":
            p = corner or INACTIVE["pole"] * f_hi
            values[name], lag = [np.log(p)], lag + 1.0 / (2 * np.pi * p)
        elif name == "rolloff":
            r = corner or INACTIVE["rolloff"] * f_hi
            values[name], lag = [np.log(r), np.log(np.sqrt(0.5))], lag + np.sqrt(2.0) / (2 * np.pi * r)
        elif name == "lowpass":
            lp = corner or INACTIVE["lowpass"] * f_hi
            values[name] = [np.log(lp)]
            lag += (np.sqrt(2.0) if structure.lowpass == 2 else 1.0) / (2 * np.pi * lp)
        elif name == "highpass":
            values[name] = [np.log(corner or f_lo / 10)]
        elif name == "antiresonance":
            f_r = float(np.exp(p_old[1]))
            f_z = f_r * np.clip((corner or f_lo) / f_r, 0.06, 0.94)
            values[name] = [np.log(f_z / f_r), np.log(np.sqrt(0.5)), leak_start(fit.context, f_z)]
    if "delay" in values and "delay" in i_old:
        values["delay"] = [max(values["delay"][0] - lag, 0.0)]
    for name in structure.factors():
        theta += values[name]
    return np.array(theta, dtype=float)
