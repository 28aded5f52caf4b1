"""The largest stable gain between the points of a sweep's grid: bracket, bisect, confirm.

A sweep (:func:`sysid.teleoperation.gain_sweep.sweep`) runs every gain of its grid once, with one
strike of the hand's path and one noise sequence for every run (common random numbers: strike 0).
What that grid says is refined here, compensator by compensator, in rounds that each simulate one
batch:

1. **Bracket.** The first unstable grid gain is the upper end ``hi``; the grid gain below it, stable
   in strike 0, is the lower end ``lo``.
2. **Bisect.** While ``hi`` - ``lo`` exceeds the resolution (the finer of the grid's step and
   ``RESOLUTION`` = 2 % of ``lo``), up to ``POINTS`` = 15 gains evenly inside the bracket are run;
   the first unstable one is the new ``hi``, the largest stable one below it the new ``lo``.
3. **Confirm.** A gain is stable when it is stable in every one of ``STRIKES`` = 8 strikes with
   independent noise: ``lo`` is run in the other seven (with the gains just below it, where the
   search steps down to if it fails), and the round that brings the bracket to its resolution runs
   its gains in all eight. On the one-sided wall the limit is often the make-and-break bounce,
   whose onset depends on the strike's noise: on the bundled testbed the cancellation loop is
   stable in 10 of 10 strikes at lambda 16.5, 9 at 17, 5 at 17.5-18, 3 at 19, so one strike can
   call a gain stable that bounces in the next, and four strikes still left the limit anywhere in
   16-18 (12 % apart between searches); with eight, 16.0-16.5. When ``lo`` fails a strike it
   becomes ``hi`` and the search steps down to the highest gain below it stable in every strike.
   The gains that are stable in strike 0 above the upper end are confirmed the same way.

The largest stable gain is the final ``lo``: stable in every strike, with an unstable gain less than
the resolution above it. So the figure depends on the physics, not on the grid: a grid of step 3 and
one of step 1 bracket the same transition and bisect it to the same 2 %. Stability need not be
monotonic in the gain (a bounce that one gain escapes and the next does not; a loop that a passivity
controller holds only in some range): the gains found stable in every strike above the upper end
are reported (``stable_again``), and do not raise the limit.

Every round is one batch of :func:`sysid.teleoperation.simulate.simulate` with one noise generator per
run: strike s of every gain sees the same noise (common random numbers within a strike). A batch
costs about the same per tick for 20 runs as for 150, so a round runs every point it can use.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sysid.errors import ParameterError
from sysid.teleoperation.compensators import Compensation
from sysid.teleoperation.criterion import ContactVerdict, Failure, contact_stable, failure_of, growth_floor_m
from sysid.teleoperation.scenarios import ContactScenario
from sysid.teleoperation.simulate import SimulationOptions, simulate
from sysid.teleoperation.transparency import CONTACT_SIGNALS, ContactFigures, contact_figures_of
from sysid.testbed import Testbed
from sysid.trace import Trace

__all__ = ["MAX_ROUNDS", "POINTS", "RESOLUTION", "STRIKES", "Limit", "Outcome", "SearchPlan", "max_rounds",
           "run_cases", "search_limits", "strike_generators"]

STRIKES = 8  # noise sequences a gain near the limit must be stable in


RESOLUTION = 0.02  # the bracket's width at the end, relative to its lower end (or the grid's step if finer)


POINTS = 15  # at most this many gains inside the bracket per round: a round narrows it up to 16-fold


CONFIRM_BELOW = 3  # gains under an unconfirmed lo confirmed in the same round


MAX_ROUNDS = 40  # a guard: the search ends long before (a few rounds; one more per failed confirmation)


@dataclass(frozen=True)
class SearchPlan:
    """What every run of a sweep shares: the testbed, the compensators, the strike (a scenario long
    enough for the criterion), the options, the criterion's slowest crossing and the noise."""

    testbed: Testbed
    compensations: dict[str, Compensation]
    scenario: ContactScenario
    options: SimulationOptions
    crossing_hz: float | None
    strikes: tuple[np.random.Generator | None, ...]  # each in its initial state; runs take copies
    progress: Callable[[int], object] | None = None

    @property
    def floor_m(self) -> float:
        """The criterion's growth floor on this testbed (:func:`~sysid.teleoperation.criterion.growth_floor_m`)."""
        return growth_floor_m(self.testbed.slave.encoder_resolution, self.testbed.master.encoder_resolution)


@dataclass(frozen=True)
class Outcome:
    """A batch of (compensator, gain, strike) runs: the trace, the criterion's verdict, the figures."""

    cases: tuple[tuple[str, float, int], ...]
    trace: Trace
    verdict: ContactVerdict
    figures: tuple[ContactFigures, ...]


@dataclass(frozen=True)
class Limit:
    """One compensator's largest stable gain (module docstring)."""

    lambda_max: float  # nan: no gain of the grid is stable in every strike
    bracket: tuple[float, float]  # (lo, hi): lo stable in every strike, hi unstable (inf: none found)
    failure: Failure | None  # how hi failed (its first failing strike)
    figures: ContactFigures | None  # the price at lambda_max (the grid's strike)
    stable_again: tuple[float, ...] = ()  # gains above hi stable in every strike


def strike_generators(testbed: Testbed, rng: np.random.Generator | None,
                      strikes: int = STRIKES) -> tuple[np.random.Generator | None, ...]:
    """The noise generators of the strikes, each in its initial state: the first is ``rng`` as given
    (the grid's), the others seeded from it; one strike when the testbed has no noise."""
    if strikes < 1:
        raise ParameterError(f"{strikes=} must be at least 1")
    noisy = testbed.master.actuator_noise > 0 or testbed.slave.force_sensor_noise > 0
    if rng is None or not noisy:
        return (None if rng is None else copy.deepcopy(rng),)
    seeds = copy.deepcopy(rng).integers(2**63, size=strikes - 1)
    return (copy.deepcopy(rng), *(np.random.default_rng(int(s)) for s in seeds))


def run_cases(plan: SearchPlan, cases: Sequence[tuple[str, float, int]]) -> Outcome:
    """Simulate (compensator, gain, strike) cases in one batch and judge them."""
    cases = tuple(cases)
    # One fresh copy of each strike's generator, shared by that strike's runs: one noise sequence each.
    fresh = {s: copy.deepcopy(g) for s in {s for _, _, s in cases} if (g := plan.strikes[s]) is not None}
    rng = [fresh[s] for _, _, s in cases] if len(fresh) == len({s for _, _, s in cases}) else None
    tr = simulate(plan.testbed, lam=np.array([g for _, g, _ in cases]),
                  compensation=[plan.compensations[nm] for nm, _, _ in cases], scenario=plan.scenario, rng=rng,
                  record=CONTACT_SIGNALS, options=plan.options, progress=plan.progress)
    verdict = contact_stable(tr, crossing_hz=plan.crossing_hz, floor_m=plan.floor_m)
    return Outcome(cases, tr, verdict, tuple(contact_figures_of(plan.testbed, tr, verdict)))


def max_rounds(lam_grid: np.ndarray) -> int:
    """An upper bound of the rounds the search needs after the grid when no confirmation fails (for a
    progress estimate): the bisections from the grid's step to the resolution at its first gain."""
    g = np.asarray(lam_grid, dtype=float)
    step = float(np.min(np.diff(g))) if g.size > 1 else float(g[0])
    return max(1, math.ceil(math.log(max(step / (RESOLUTION * g[0]), 1.0), POINTS + 1)))


@dataclass
class _Bracket:
    """One compensator's search in progress (mutable: the rounds update it)."""

    lo: float | None  # stable in strike 0
    hi: float  # unstable in some strike (inf: none found)
    lo_figures: ContactFigures | None
    failure: Failure | None  # how hi failed
    step: float  # the grid's
    strikes: int
    confirmed: bool  # lo stable in every strike
    below: list[tuple[float, bool, ContactFigures | None]]  # gains under lo stable in strike 0 (ascending)
    islands: list[float] = field(default_factory=list)  # above hi, stable in strike 0: to confirm
    stable_again: list[float] = field(default_factory=list)

    def resolution(self) -> float:
        return math.inf if self.lo is None else min(self.step, RESOLUTION * self.lo)

    def narrow(self) -> bool:
        return self.lo is None or math.isinf(self.hi) or self.hi - self.lo <= self.resolution() * (1 + 1e-9)

    def cases(self, name: str) -> list[tuple[str, float, int]]:
        """This round's runs: the confirmations in the other strikes and the bisection's points (in
        strike 0, or in every strike when this round brings the bracket to its resolution)."""
        more = range(1, self.strikes)
        out = [(name, g, s) for g in self._unconfirmed() + self.islands for s in more]
        if not self.narrow():
            assert self.lo is not None
            width = self.hi - self.lo
            m = min(POINTS, max(1, math.ceil(width / self.resolution() - 1e-9) - 1))
            last = width / (m + 1) <= self.resolution() * (1 + 1e-9)
            out += [(name, self.lo + width * (i + 1) / (m + 1), s)
                    for i in range(m) for s in (range(self.strikes) if last else (0,))]
        return out

    def _unconfirmed(self) -> list[float]:
        """lo when it is not confirmed, and the unconfirmed gains just below it (up to
        ``CONFIRM_BELOW``, down to a confirmed one): when lo fails a strike, the same round has
        tried where the search steps down to."""
        if self.confirmed or self.lo is None:
            return []
        out = [self.lo]
        for g, ok, _ in reversed(self.below):
            if ok or len(out) > CONFIRM_BELOW:
                break
            out.append(g)
        return out

    def update(self, judged: dict) -> None:
        """Apply one round's verdicts (module docstring, steps 2 and 3)."""
        self.stable_again += [g for g in self.islands if judged[g].stable]
        self.islands = []
        tried = self._unconfirmed()
        if tried:
            if not judged[tried[0]].stable:  # lo becomes hi; the bisection's points above it do not count
                self._step_down(tried, judged)
                return
            self.confirmed = True
        for g in tried:
            judged.pop(g)
        for g in [g for g in judged if g <= (self.lo or 0) or g >= self.hi]:
            judged.pop(g)
        points = sorted(judged)
        bad = [g for g in points if not judged[g].stable]
        if bad:
            self.hi, self.failure = bad[0], judged[bad[0]].failure
        above = [g for g in points if g > self.hi and judged[g].stable]
        self.stable_again += [g for g in above if judged[g].confirmed]
        self.islands = [g for g in above if not judged[g].confirmed]  # confirmed in the next round
        good = [g for g in points if g < self.hi]
        if good:
            self.below += [(self.lo, self.confirmed, self.lo_figures)]  # type: ignore[list-item]
            self.below += [(g, judged[g].confirmed, judged[g].figures) for g in good[:-1]]
            top = judged[good[-1]]
            self.lo, self.confirmed, self.lo_figures = good[-1], top.confirmed, top.figures

    def _step_down(self, tried: list[float], judged: dict) -> None:
        """lo failed a strike: the highest gain tried that is stable in every strike becomes lo, the
        lowest failing one above it hi; when none is, the next gain below is lo, to be confirmed."""
        self.hi, self.failure = tried[0], judged[tried[0]].failure
        for g in tried[1:]:  # the top entries of below, from the top
            _, _, figures = self.below.pop()
            if judged[g].stable:
                self.lo, self.confirmed, self.lo_figures = g, True, figures
                return
            self.hi, self.failure = g, judged[g].failure
        self.lo, self.confirmed, self.lo_figures = self.below.pop() if self.below else (None, True, None)


@dataclass(frozen=True)
class _Judged:
    """One gain's runs in a round: stable in every one; whether they were every strike (strike 0
    run now or before); the first failing strike's failure; the lowest strike's figures."""

    stable: bool
    confirmed: bool
    failure: Failure | None
    figures: ContactFigures | None


def _judge(out: Outcome, name: str, strikes: int) -> dict[float, _Judged]:
    """Per gain of ``name``'s runs in the batch (see :class:`_Judged`); a gain run in strikes
    1 ... ``strikes`` - 1 only had strike 0 stable before."""
    runs: dict[float, list[int]] = {}
    for i, (nm, g, _) in enumerate(out.cases):
        if nm == name:
            runs.setdefault(g, []).append(i)
    judged = {}
    for g, idx in runs.items():
        idx = sorted(idx, key=lambda i: out.cases[i][2])
        bad = [i for i in idx if not out.verdict.stable[i]]
        ran = {out.cases[i][2] for i in idx}
        judged[g] = _Judged(not bad, not bad and len(ran | {0}) == strikes,
                            failure_of(out.trace, out.verdict, bad[0]) if bad else None,
                            out.figures[idx[0]] if out.cases[idx[0]][2] == 0 else None)
    return judged


def _bracket(grid: Outcome, lam_grid: np.ndarray, row: int, step: float, strikes: int) -> _Bracket:
    """Compensator ``row``'s bracket from the grid's batch."""
    n = lam_grid.size
    stable = grid.verdict.stable[row * n:(row + 1) * n]
    figures = grid.figures[row * n:(row + 1) * n]
    bad = np.nonzero(~stable)[0]
    j = int(bad[0]) if bad.size else n
    one = strikes == 1  # one strike: the grid's verdicts are final
    islands = [float(g) for g in lam_grid[j + 1:][stable[j + 1:]]]
    return _Bracket(lo=float(lam_grid[j - 1]) if j > 0 else None, hi=float(lam_grid[j]) if j < n else math.inf,
                    lo_figures=figures[j - 1] if j > 0 else None,
                    failure=failure_of(grid.trace, grid.verdict, row * n + j) if j < n else None, step=step,
                    strikes=strikes, confirmed=one or j == 0,
                    below=[(float(lam_grid[k]), one, figures[k]) for k in range(max(j - 1, 0))],
                    islands=[] if one else islands, stable_again=islands if one else [])


def search_limits(plan: SearchPlan, lam_grid: np.ndarray, names: Sequence[str], grid: Outcome, *,
                  run: Callable[[SearchPlan, Sequence[tuple[str, float, int]]], Outcome] = run_cases
                  ) -> dict[str, Limit]:
    """Each compensator's :class:`Limit` from the grid's batch ``grid`` (one run per (name, gain)
    in the order of ``names`` and ``lam_grid``), refined in rounds (module docstring), each round's
    cases simulated and judged by ``run``."""
    step = float(np.min(np.diff(lam_grid))) if lam_grid.size > 1 else math.inf
    k = len(plan.strikes)
    brackets = {nm: _bracket(grid, lam_grid, i, step, k) for i, nm in enumerate(names)}
    for _ in range(MAX_ROUNDS):
        todo = {nm: c for nm, c in ((nm, b.cases(nm)) for nm, b in brackets.items()) if c}
        if not todo:
            break
        out = run(plan, [c for cs in todo.values() for c in cs])
        for nm in todo:
            brackets[nm].update(_judge(out, nm, k))
    else:
        raise ParameterError(f"the search for the stable gains did not end within {MAX_ROUNDS} rounds")
    return {nm: _limit(b) for nm, b in brackets.items()}


def _limit(b: _Bracket) -> Limit:
    lo = math.nan if b.lo is None else b.lo
    return Limit(lo, (lo, b.hi), b.failure, b.lo_figures, tuple(sorted(g for g in set(b.stable_again) if g > b.hi)))
