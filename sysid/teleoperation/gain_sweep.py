"""Sweeps of the force-feedback gain: each compensator's largest stable gain, at one communication delay or many.

:func:`sweep` runs every (compensator, gain) pair of a grid in one batch of
:func:`sysid.teleoperation.simulate.simulate`, applies the stability criterion of
:mod:`sysid.teleoperation.criterion` and refines each compensator's limit between the grid's points
(:mod:`sysid.teleoperation.limit_search`: bracket, confirm in several strikes, bisect);
:func:`predicted_limits` gives the linear loop's answer to compare with
(:mod:`sysid.teleoperation.internal_loop`), and :func:`criterion_crossing_hz` the slowest frequency
its loops cross at, which sets how long the criterion must watch a run; :func:`delay_sweep` repeats
the sweep at each of several communication delays. What a stabiliser costs is measured in
:mod:`sysid.teleoperation.transparency`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from sysid.errors import ParameterError
from sysid.teleoperation.compensators import Compensation
from sysid.teleoperation.criterion import Failure, criterion_span_s
from sysid.teleoperation.internal_loop import StabilityLimit, lambda_max
from sysid.teleoperation.limit_search import (
    RESOLUTION,
    STRIKES,
    SearchPlan,
    run_cases,
    search_limits,
    strike_generators,
)
from sysid.teleoperation.scenarios import DEFAULT_CONTACT, ContactScenario
from sysid.teleoperation.simulate import DEFAULT_OPTIONS, SimulationOptions
from sysid.teleoperation.transparency import ContactFigures
from sysid.testbed import Testbed

__all__ = ["DelaySweep", "SweepResult", "criterion_crossing_hz", "criterion_scenario", "delay_sweep",
           "predicted_limits", "sweep"]


def _filter_key(ba) -> tuple | None:
    return None if ba is None else tuple(np.asarray(v, dtype=float).tobytes() for v in ba)


def _filter_of(key: tuple | None):
    return None if key is None else tuple(np.frombuffer(v, dtype=float) for v in key)


@lru_cache(maxsize=64)
def _linear_limit(testbed: Testbed, mu: float, filters: tuple, damping: float) -> StabilityLimit:
    """lambda_max of the linear loop with these filters (as bytes: hashable) and damping, memoised:
    a study asks for the same loop's limit for its prediction, its criterion and its progress."""
    cancel, command, force = (_filter_of(k) for k in filters)
    c = Compensation(cancel_ba=cancel, command_filter_ba=command, force_filter_ba=force, damping=damping)
    return lambda_max(testbed.master_model(), testbed, mu=mu, compensation=c)


def _limit_of(testbed: Testbed, c: Compensation, mu: float) -> StabilityLimit:
    """The linear loop's limit of ``c`` without its passivity controller."""
    keys = tuple(_filter_key(ba) for ba in (c.cancel_ba, c.command_filter_ba, c.force_filter_ba))
    return _linear_limit(testbed, float(mu), keys, float(c.damping))


def predicted_limits(testbed: Testbed, compensations: dict[str, Compensation], *,
                     mu: float = 1.0) -> dict[str, StabilityLimit]:
    """lambda_max of each named linear compensation from the linear loop
    (:func:`sysid.teleoperation.internal_loop.lambda_max`), on the testbed's true master, with the
    same discrete delays and filters as the simulation. A compensation with the passivity
    controller (a damper that varies from tick to tick: no transfer function) has none, and is left
    out."""
    return {name: _limit_of(testbed, c, mu) for name, c in compensations.items() if not c.passivity}


def criterion_crossing_hz(testbed: Testbed, compensations: dict[str, Compensation], *,
                          mu: float = 1.0) -> float | None:
    """The slowest frequency at which one of the compensators' loops loses stability, as the linear
    loop predicts it [Hz]: the Nyquist crossing of each one's limit
    (:func:`sysid.teleoperation.internal_loop.lambda_max`; for a passivity compensator, of the same
    loop without the passivity controller, whose oscillation that controller damps). A crossing at
    DC (a static runaway, which the criterion's saturation clause catches) does not oscillate and
    is left out; None when no loop crosses."""
    found = []
    for c in compensations.values():
        lim = _limit_of(testbed, c, mu)
        if math.isfinite(lim.lambda_max) and lim.frequency_hz > 0:
            found.append(lim.frequency_hz)
    return min(found) if found else None


def criterion_scenario(scenario: ContactScenario, crossing_hz: float | None) -> ContactScenario:
    """The strike, lengthened (to a tenth of a second) when it ends before the criterion's window
    for that slowest crossing does (:func:`sysid.teleoperation.criterion.criterion_span_s`)."""
    need = scenario.hold_start_s + criterion_span_s(crossing_hz)
    if scenario.duration_s >= need:
        return scenario
    return replace(scenario, duration_s=math.ceil(need * 10 - 1e-9) / 10)


@dataclass(frozen=True)
class SweepResult:
    """Each compensator's verdicts over the gain grid (rows in the order of ``names``) and its limit."""

    lam_grid: np.ndarray
    names: tuple[str, ...]
    stable: np.ndarray  # (n_compensators, n_lambda) bool, in the grid's strike
    max_gap_m: np.ndarray
    oscillation_rms_m: np.ndarray
    lambda_max: dict[str, float]  # the largest gain stable in every strike below an unstable one (nan: none)
    censored: dict[str, bool]  # True when the grid's top was stable (the limit lies above)
    criterion: str
    failure: dict[str, Failure] = field(default_factory=dict)  # the bracket's unstable end (absent if none)
    figures: dict[str, tuple[ContactFigures, ...]] = field(default_factory=dict)  # per gain of the grid
    growth_rate_per_s: np.ndarray | None = None  # (n_compensators, n_lambda): the envelope's
    bracket: dict[str, tuple[float, float]] = field(default_factory=dict)  # (stable, unstable: inf if none)
    stable_again: dict[str, tuple[float, ...]] = field(default_factory=dict)  # stable gains above the bracket
    figures_at_limit: dict[str, ContactFigures] = field(default_factory=dict)  # at each lambda_max
    duration_s: float = math.nan  # the runs' length as simulated (lengthened for the criterion)
    crossing_hz: float | None = None  # the slowest predicted crossing the criterion watched for
    strikes: int = 1  # noise sequences each gain near a limit was run with
    resolution: float = RESOLUTION  # the bisection's, relative to the limit (or the grid's step if finer)


def sweep(
    testbed: Testbed,
    compensations: dict[str, Compensation],
    lam_grid,
    *,
    scenario: ContactScenario = DEFAULT_CONTACT,
    rng: np.random.Generator | None = None,
    options: SimulationOptions = DEFAULT_OPTIONS,
    progress: Callable[[int], object] | None = None,
    strikes: int = STRIKES,
) -> SweepResult:
    """Largest stable gain of each compensator: the grid in one batch, then each limit refined.

    Parameters
    ----------
    testbed : Testbed
    compensations : dict
        Name -> :class:`~sysid.teleoperation.compensators.Compensation`.
    lam_grid : array (n,)
        Force-feedback gains, ascending.
    scenario : ContactScenario
        The strike. Its runs are lengthened to what the criterion needs for the slowest crossing
        the linear loop predicts (:func:`criterion_scenario`, :func:`criterion_crossing_hz`).
    rng : numpy Generator
        Noise source (required when the testbed has noise); every run of the grid sees the same
        noise, and ``strikes`` - 1 more sequences seeded from it confirm the gains near a limit.
    options : SimulationOptions
        The position scale and the wall's kind (a wall that also pulls: the linear loop's plant);
        the runs' names are the sweep's own.
    progress : callable, optional
        Called with the number of ticks done since its last call.
    strikes : int
        Noise sequences a gain near the limit must be stable in
        (:mod:`sysid.teleoperation.limit_search`).

    Returns
    -------
    SweepResult

    Notes
    -----
    The criterion is :func:`~sysid.teleoperation.criterion.contact_stable`. From the first unstable
    grid gain and the stable one below it, the limit is confirmed in every strike and bisected to
    the finer of the grid's step and 2 % (:func:`~sysid.teleoperation.limit_search.search_limits`);
    gains stable above the bracket (stability is not always monotonic in the gain) are reported in
    ``stable_again`` and do not count. ``failure`` says how the bracket's unstable end failed
    (:func:`~sysid.teleoperation.criterion.failure_of`), ``figures`` what each grid run costs and
    ``figures_at_limit`` what the limit costs (:func:`~sysid.teleoperation.transparency.contact_figures_of`).

    Examples
    --------
    The standard controller (predicted limit 5.6) at lambda = 8 on the noise-free testbed, with a
    short strike (the criterion's window starts 0.5 s after the hold):

    >>> from sysid.teleoperation.compensators import STANDARD
    >>> from sysid.teleoperation.gain_sweep import sweep
    >>> from sysid.teleoperation.scenarios import ContactScenario
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> strike = ContactScenario(approach_speed_m_s=0.05, press_depth_m=0.005, duration_s=1.2)
    >>> res = sweep(DEFAULT_TESTBED.ideal(), {"standard": STANDARD}, [8.0], scenario=strike)
    >>> res.lambda_max["standard"]  # no gain of the grid is stable
    nan
    >>> res.failure["standard"].mode
    'contact lost'
    """
    scenario.check(for_criterion=True)
    lam_grid = np.asarray(lam_grid, dtype=float)
    if lam_grid.ndim != 1 or lam_grid.size == 0 or np.any(np.diff(lam_grid) <= 0) or not np.all(lam_grid > 0):
        raise ParameterError(f"the sweep's gains must be positive and ascending (got {lam_grid})")
    names = tuple(compensations)
    crossing = criterion_crossing_hz(testbed, compensations, mu=options.mu)
    plan = SearchPlan(testbed, compensations, criterion_scenario(scenario, crossing), replace(options, names=None),
                      crossing, strike_generators(testbed, rng, strikes), progress)
    grid = run_cases(plan, [(nm, float(g), 0) for nm in names for g in lam_grid])
    limits = search_limits(plan, lam_grid, names, grid)
    v, shape = grid.verdict, (len(names), lam_grid.size)
    per_compensator = {nm: grid.figures[i * lam_grid.size:(i + 1) * lam_grid.size] for i, nm in enumerate(names)}
    return SweepResult(
        lam_grid, names, v.stable.reshape(shape), v.max_gap_m.reshape(shape), v.oscillation_rms_m.reshape(shape),
        {nm: lim.lambda_max for nm, lim in limits.items()},
        {nm: math.isinf(lim.bracket[1]) for nm, lim in limits.items()},
        v.criterion, {nm: lim.failure for nm, lim in limits.items() if lim.failure is not None}, per_compensator,
        growth_rate_per_s=v.growth_rate_per_s.reshape(shape), bracket={nm: lim.bracket for nm, lim in limits.items()},
        stable_again={nm: lim.stable_again for nm, lim in limits.items()},
        figures_at_limit={nm: lim.figures for nm, lim in limits.items() if lim.figures is not None},
        duration_s=plan.scenario.duration_s, crossing_hz=crossing, strikes=len(plan.strikes))


@dataclass(frozen=True)
class DelaySweep:
    """Each compensator's largest stable gain at each communication delay (see :func:`delay_sweep`)."""

    delay_ms: tuple[float, ...]  # the delays simulated: whole ticks each way
    delay_samples: tuple[int, ...]
    lambda_max: dict[str, tuple[float, ...]]  # per delay (nan: no gain of the grid stable)
    censored: dict[str, tuple[bool, ...]]  # per delay: stable over the whole grid
    predicted: dict[str, tuple[float, ...]]  # the linear compensators' predicted limits per delay
    stable_again: dict[str, tuple[tuple[float, ...], ...]] = field(default_factory=dict)  # per delay
    duration_s: tuple[float, ...] = ()  # per delay: the runs' length as simulated


def delay_sweep(
    testbed: Testbed,
    compensations: dict[str, Compensation],
    lam_grid,
    delay_samples: Sequence[int],
    *,
    scenario: ContactScenario = DEFAULT_CONTACT,
    seed: int = 1,
    options: SimulationOptions = DEFAULT_OPTIONS,
    progress: Callable[[int], object] | None = None,
) -> DelaySweep:
    """:func:`sweep` and :func:`predicted_limits` with the testbed's ``loop.comm_delay_samples`` set to
    each of ``delay_samples`` in turn.

    Every delay's runs see the same noise (a generator seeded with ``seed`` each time: common random
    numbers), so the limits differ by the delay, not by the draw.
    """
    fs = testbed.loop.rate_hz
    sims: dict[str, list[float]] = {nm: [] for nm in compensations}
    cens: dict[str, list[bool]] = {nm: [] for nm in compensations}
    again: dict[str, list[tuple[float, ...]]] = {nm: [] for nm in compensations}
    durations = []
    pred: dict[str, list[float]] = {nm: [] for nm, c in compensations.items() if not c.passivity}
    for d in delay_samples:
        tb = replace(testbed, loop=replace(testbed.loop, comm_delay_samples=int(d)))
        res = sweep(tb, compensations, lam_grid, scenario=scenario, rng=np.random.default_rng(seed), options=options,
                    progress=progress)
        durations.append(res.duration_s)
        for nm in compensations:
            sims[nm].append(res.lambda_max[nm])
            cens[nm].append(res.censored[nm])
            again[nm].append(res.stable_again[nm])
        for nm, lim in predicted_limits(tb, compensations, mu=options.mu).items():
            pred[nm].append(lim.lambda_max)
    return DelaySweep(tuple(1e3 * int(d) / fs for d in delay_samples), tuple(int(d) for d in delay_samples),
                      {nm: tuple(v) for nm, v in sims.items()}, {nm: tuple(v) for nm, v in cens.items()},
                      {nm: tuple(v) for nm, v in pred.items()}, {nm: tuple(v) for nm, v in again.items()},
                      tuple(durations))
