"""Which factors the data support: a table of structures, every row fitted, one rule to choose.

The rows (:func:`rows`) are the plant with every combination of the factors that apply:

=======================  ======================================================================
factor                   applies
=======================  ======================================================================
delay                    in every row but the bare one when the options leave it free (a delay
                         the data do not show lands on 0); in every row with ``--delay``; in
                         none when declared (``--delay-ms``); with ``--no-delay`` the delayed
                         rows are fitted as alternatives that are never chosen
drive pole, roll-off     each, or both
sensor high-pass 1 or 2  velocity and acceleration sensors, unless ``--sensor`` declares one
sensor low-pass          never fitted: its response is a drive pole's or a roll-off's, so a lag
                         the data show is the device's; a known one is declared (``--sensor``)
antiresonance            the reduced model, unless the data show one resonance peak with no
                         antiresonance below it
=======================  ======================================================================

Rows are fitted by parameter count, each from the solutions of the rows it extends by one factor
and its own starts, which race a few solver steps (a basin shows after a few steps, not in a
start's cost). :func:`choose` takes the simplest row whose held-out chi2 is within
max(best, noise floor) / (1 - MIN_IMPROVEMENT); rows larger than one at the noise are skipped.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import product

import numpy as np

from sysid.chain import Antiresonance, Chain, Delay, DrivePole, DriveRolloff, Factor, SensorHighpass
from sysid.errors import FitError
from sysid.identification.bins import Bins
from sysid.identification.fit import Context, Fit, Solve, Spec, Structure, at_bound, by_initial_cost, fit_structure
from sysid.identification.heldout import HeldOut, held_out, noise_floor

__all__ = ["LADDER", "MIN_IMPROVEMENT", "SEARCH_TOL", "FittedChain", "Scored", "Table", "TablePlan", "choose",
           "extended", "fit_table", "fitted_chain", "rows", "to_the_noise"]

MIN_IMPROVEMENT = 0.05
SEARCH_TOL = 1e-5  # the rows' fits: the comparisons need far less than the final fit's precision
RACE_NFEV = 8  # a row's starts race this many evaluations; the two ahead are solved
LADDER: tuple[type[Factor], ...] = (Delay, SensorHighpass, DrivePole, DriveRolloff, Antiresonance)
INACTIVE_ANTIRESONANCE_RATIO = (0.06, 0.94)
_LAGS = ((), (DrivePole,), (DriveRolloff,), (DrivePole, DriveRolloff))


def rows(plant: str, context: Context, *, delay: bool | None, antiresonance: bool = False) -> list[Structure]:
    """The table's rows, simplest first; ``delay`` False makes the delayed rows alternatives."""
    declared_delay = context.delay_known
    highpass = (0,) if context.output_order == 0 or context.declares(SensorHighpass) else (0, 2, 1)
    with_delay = (False,) if declared_delay else (True,) if delay is not False else (False, True)
    out = [] if delay is True and not declared_delay else [Structure(plant)]
    for anti, lags, hp, d in product((False, True) if antiresonance else (False,), _LAGS, highpass, with_delay):
        specs = [Spec(k) for k in lags] + ([Spec(Delay)] if d else []) + ([Spec(Antiresonance)] if anti else [])
        specs += [Spec(SensorHighpass, hp)] if hp else []
        if specs:
            out.append(Structure(plant, tuple(specs)))
    return sorted(dict.fromkeys(out), key=lambda s: (s.n_params, len(s.specs), s.label()))


@dataclass(frozen=True)
class Scored:
    """A row fitted, with its held-out figures; ``eligible`` False for an excluded alternative."""

    fit: Fit
    heldout: HeldOut
    eligible: bool = True

    @property
    def structure(self) -> Structure:
        return self.fit.structure

    @property
    def chi2(self) -> float:
        return self.heldout.chi2


@dataclass(frozen=True)
class Table:
    """Every row fitted (in that order), the one chosen, and the rows skipped."""

    scored: tuple[Scored, ...]
    chosen: Scored
    skipped: tuple[Structure, ...] = ()

    def better_alternative(self) -> Scored | None:
        """The best ineligible row that predicts better than the chosen one by the rule."""
        alternatives = [s for s in self.scored if not s.eligible
                        and s.chi2 <= (1.0 - MIN_IMPROVEMENT) * self.chosen.chi2]
        return min(alternatives, key=lambda s: s.chi2, default=None)

    def record(self) -> dict:
        """structure label -> its held-out chi2 (MODEL.json ``tried``)."""
        return {s.structure.label(): s.chi2 for s in self.scored}

    def best_prediction(self) -> float:
        return min(s.chi2 for s in self.scored)

    def explain(self) -> list[dict]:
        """The scored table for ``teleid fit --explain``, one row per structure."""
        return [{"structure": s.structure.label(), "parameters": s.structure.n_params, "heldout_chi2": s.chi2,
                 "noise_floor": noise_floor(s.heldout), "eligible": s.eligible, "chosen": s is self.chosen}
                for s in self.scored] + [{"structure": r.label(), "parameters": r.n_params, "heldout_chi2": None,
                                          "noise_floor": None, "eligible": False, "chosen": False,
                                          "skipped": "a row with fewer parameters predicts to the noise"}
                                         for r in self.skipped]


def to_the_noise(s: Scored) -> bool:
    """Held-out records predicted to their noise: no larger row can be chosen."""
    return s.chi2 <= noise_floor(s.heldout) / (1.0 - MIN_IMPROVEMENT)


def choose(scored: Sequence[Scored]) -> Scored:
    """The one rule: the simplest eligible row within the noise of the best."""
    eligible = [s for s in scored if s.eligible] or list(scored)
    best = min(s.chi2 for s in eligible)
    near = [s for s in eligible if s.chi2 <= max(best, noise_floor(s.heldout)) / (1.0 - MIN_IMPROVEMENT)]
    return min(near, key=lambda s: (s.structure.n_params, s.chi2))


@dataclass(frozen=True)
class TablePlan:
    """How one table is fitted: ``starts(row, sub_rows, new_kinds)`` the row's own starts (``sub_rows``
    the fitted rows it extends, its parent first); rows with an ``excluded`` kind are never chosen."""

    rows: Sequence[Structure]
    starts: Callable[[Structure, list, set], list]
    excluded: frozenset = frozenset()
    weights: str = "sigma"
    max_nfev: int = 200


def fit_table(bins: Bins, context: Context, plan: TablePlan, *, already: Sequence[Scored] = ()) -> Table:
    """Fit, score and choose from every row of ``plan`` (those in ``already`` as fitted); FitError if none fits."""
    done = {s.structure: s for s in already}
    fitted = {st: s.fit for st, s in done.items()}
    scored: list[Scored] = []
    for row in plan.rows:
        if any(s.eligible and to_the_noise(s) and s.structure.n_params < row.n_params for s in scored):
            break  # a simpler row predicts to the noise: the rule could not choose this one or any after it
        s = done.get(row) or _scored(bins, context, plan, row, fitted)
        if s is not None:
            fitted[row] = s.fit
            scored.append(s)
    if not scored:
        raise FitError(f"none of the {len(plan.rows)} structures could be fitted from any starting point")
    return Table(tuple(scored), choose(scored), skipped=tuple(r for r in plan.rows if r not in fitted))


def _scored(bins: Bins, context: Context, plan: TablePlan, row: Structure, fitted: dict) -> Scored | None:
    """``row`` fitted from its sub-rows' solutions extended and the closest of its own starts."""
    # the fitted rows it extends by one factor, the one without its last LADDER factor first
    kinds = sorted((s.kind for s in row.specs), key=lambda k: -LADDER.index(k) if k in LADDER else 0)
    subs = [f for f in (fitted.get(row.minus(k)) for k in kinds) if f is not None]
    parent = subs[0] if subs else None
    new = {s.kind for s in row.specs} - (set() if parent is None else {s.kind for s in parent.structure.specs})
    own = by_initial_cost(bins, row, context, plan.starts(row, subs, new), weights=plan.weights)
    starts = [extended(f, row) for f in subs] + own[:1 if subs else 2]
    try:
        fit = fit_structure(bins, row, context, starts, weights=plan.weights,
                            solve=Solve(max_nfev=plan.max_nfev, max_starts=len(starts), tol=SEARCH_TOL, race=RACE_NFEV))
    except FitError:
        return None
    return Scored(fit, held_out(fit), not any(row.get(k) for k in plan.excluded))


def extended(fit: Fit, structure: Structure, **corner_hz: float) -> np.ndarray:
    """A start for ``structure`` from a sub-row's ``fit``: each new factor nearly inactive or at its
    ``corner_hz``, the delay shortened by the new lags' group delay (the same response to second order)."""
    old = fit.structure
    p_old = np.asarray(fit.theta, dtype=float)
    f_mode = float(np.exp(p_old[1])) if old.plant == "reduced" else float("nan")
    theta = list(p_old[: old.n_plant])
    lag = 0.0
    values: dict = {}
    old_slices = {s.kind: sl for s, sl in old.slices()}
    for spec, _ in structure.slices():
        if spec.kind in old_slices:
            values[spec.kind] = list(p_old[old_slices[spec.kind]])
            continue
        v = spec.kind.inactive(fit.bins.band_hz, spec.order)
        corner = corner_hz.get(spec.kind.LABEL)
        if corner is not None:
            v = v.copy()
            v[0] = corner
        if spec.kind is Antiresonance:
            ratio = np.clip(v[0] / f_mode, *INACTIVE_ANTIRESONANCE_RATIO)
            v = np.array([ratio * f_mode, v[1], max(float(fit.context.leak_hz or v[2]), 1e-6)])
            v[2] = v[0] * np.clip(v[2] / v[0], 0.0101, 0.891)
        lag += spec.kind.lag_s(v, spec.order)
        values[spec.kind] = list(spec.kind.theta_of(v[None, :], np.array([f_mode]))[0])
    if Delay in values and Delay in old_slices:
        values[Delay] = [max(values[Delay][0] - lag, 0.0)]
    for spec, _ in structure.slices():
        theta += values[spec.kind]
    return np.array(theta, dtype=float)


@dataclass(frozen=True)
class FittedChain:
    """The chain a table chose, as both models report it."""

    chain: Chain
    structure: str  # the row's label
    uncertainties: dict = field(default_factory=dict)  # 1-sigma of each fitted parameter in its unit, not at a bound
    at_bound: dict = field(default_factory=dict)  # name -> ("lower" or "upper", the bound)
    delay_detected: bool = False  # left free by the options, and above 3 sigma
    alternative: tuple[str, float, float] | None = None  # an excluded row that predicts better: label, chi2s
    tried: dict = field(default_factory=dict)  # label -> held-out chi2, every row fitted
    explain: tuple = ()  # the scored table


def fitted_chain(fit: Fit, table: Table | None, cov: np.ndarray, delay: bool | None) -> FittedChain:
    """The :class:`FittedChain` of the final ``fit`` of ``table`` (or None), ``cov`` its covariance."""
    bound = at_bound(fit)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    out = {}
    for spec, sl in fit.structure.slices():
        for k, pname in enumerate(spec.kind.NAMES):
            key = pname.removeprefix("log ")
            if key not in bound:
                i = sl.start + k
                out[key] = float(sd[i]) if not pname.startswith("log ") else float(np.exp(fit.theta[i]) * sd[i])
    chain = fit.chain
    detected = bool(fit.structure.get(Delay) and delay is None and "delay_s" in out
                    and chain.delay_s > 3 * out["delay_s"])
    alternative, tried, explain = None, {}, ()  # type: tuple[str, float, float] | None, dict, tuple
    if table is not None:
        alt = table.better_alternative()
        if alt is not None:
            alternative = (alt.structure.label(), alt.chi2, table.chosen.chi2)
        tried, explain = table.record(), tuple(table.explain())
    return FittedChain(chain=chain, structure=fit.structure.label(), uncertainties=out, at_bound=bound,
                       delay_detected=detected, alternative=alternative, tried=tried, explain=explain)
