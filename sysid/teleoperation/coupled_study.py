"""What ``teleid run-controller --testbed 3-axis`` computes: each N-axis compensator's stable gain, simulated
and predicted.

:func:`run_axes_study` takes an N-axis testbed, a frozen :class:`AxesStudyRequest` and the coupled
cancellation filter, and returns a frozen :class:`AxesStudyResult`:

1. the compensators (:data:`~sysid.teleoperation.coupled_loop.AXES_COMPENSATORS`): ``standard``
   (none), ``cancellation`` (the coupled filter), ``per-axis`` (its diagonal alone:
   :func:`sysid.state_space.diagonal_system`);
2. each one's predicted limit, the generalised Nyquist criterion on det(I + lam L) and, beside it,
   every axis's one-axis limit (:func:`sysid.teleoperation.coupled_nyquist.coupled_limit`);
3. single runs at given gains, or the sweep (:func:`axes_sweep`): every (compensator, gain) of the
   grid in one batch of :func:`sysid.teleoperation.coupled_loop.simulate_axes`, judged by the one-axis
   criterion along the wall's normal (:func:`sysid.teleoperation.criterion.contact_stable`), then
   each compensator's bracket [last stable, first unstable] narrowed by ``refine`` rounds of
   ``points`` gains each, all compensators in one batch per round.

Every batch sees the same noise (a generator seeded with ``seed`` for each: common random
numbers), so a gain's verdict does not depend on which batch it was run in.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from sysid.coupled_testbed import CoupledTestbed
from sysid.errors import ParameterError
from sysid.state_space import DiscreteStateSpace, diagonal_system
from sysid.teleoperation.coupled_loop import (
    AXES_COMPENSATORS,
    DEFAULT_AXES_OPTIONS,
    AxesCompensation,
    AxesOptions,
    AxesTrace,
    simulate_axes,
)
from sysid.teleoperation.coupled_nyquist import CoupledLimit, coupled_limit
from sysid.teleoperation.criterion import CRITERION_TEXT, ContactVerdict, Failure, contact_stable, failure_of
from sysid.teleoperation.scenarios import DEFAULT_CONTACT, ContactScenario

__all__ = ["DEFAULT_SWEEP", "AxesStudyRequest", "AxesStudyResult", "AxesSweep", "SweepSettings", "axes_compensations",
           "axes_sweep", "run_axes_study"]


def axes_compensations(names, cancel: DiscreteStateSpace | None) -> dict[str, AxesCompensation]:
    """The named N-axis compensators; ``cancellation`` and ``per-axis`` need the coupled filter."""
    out = {}
    for name in names:
        if name not in AXES_COMPENSATORS:
            raise ParameterError(f"compensator {name!r} is not one of {', '.join(AXES_COMPENSATORS)} "
                                 "(the compensators of an N-axis loop)")
        if name == "standard":
            out[name] = AxesCompensation()
            continue
        if cancel is None:
            raise ParameterError(f"the {name} compensator needs the coupled cancellation filter")
        out[name] = AxesCompensation(cancel if name == "cancellation" else diagonal_system(cancel))
    return out


@dataclass(frozen=True)
class AxesSweep:
    """Each compensator's verdicts on the grid and its stable gain, narrowed by bisection.

    Attributes
    ----------
    lam_grid : ndarray
    names : tuple of str
    stable : ndarray (compensators, grid) bool
    lambda_max : dict
        The largest stable gain found below the first unstable one (nan: none on the grid).
    first_unstable : dict
        The smallest unstable gain found (inf: every gain of the grid was stable).
    censored : dict
        Every gain of the grid was stable (the limit lies above it).
    failure : dict
        How the run at ``first_unstable`` failed (absent when none did).
    criterion : str
    """

    lam_grid: np.ndarray
    names: tuple[str, ...]
    stable: np.ndarray
    lambda_max: dict[str, float]
    first_unstable: dict[str, float]
    censored: dict[str, bool]
    failure: dict[str, Failure]
    criterion: str = CRITERION_TEXT


@dataclass(frozen=True)
class SweepSettings:
    """How :func:`axes_sweep` runs its batches.

    Attributes
    ----------
    scenario : ContactScenario
        The strike; it must leave the criterion its window after the hold starts.
    seed : int
        Of the noise, the same for every batch.
    options : AxesOptions
        The position scale and the wall's kind.
    refine, points : int
        Rounds of narrowing each bracket, and gains tried inside it per round: the bracket shrinks
        by points + 1 per round.
    """

    scenario: ContactScenario = DEFAULT_CONTACT
    seed: int = 1
    options: AxesOptions = DEFAULT_AXES_OPTIONS
    refine: int = 3
    points: int = 3


DEFAULT_SWEEP = SweepSettings()


@dataclass
class _Brackets:
    """Each compensator's last stable and first unstable gain so far, and how that one failed."""

    lo: dict[str, float]
    hi: dict[str, float]
    failure: dict[str, Failure]

    def update(self, name: str, gains: np.ndarray, stable: np.ndarray, trace: AxesTrace, verdict: ContactVerdict,
               offset: int) -> None:
        """The verdicts of ``gains`` (ascending, within the bracket) for ``name``, runs ``offset`` on."""
        bad = np.flatnonzero(~stable)
        first = int(bad[0]) if bad.size else gains.size
        if first:
            self.lo[name] = float(gains[first - 1])
        if bad.size:
            self.hi[name] = float(gains[first])
            self.failure[name] = failure_of(trace.normal_trace(), verdict, offset + first)


def _judge(testbed: CoupledTestbed, settings: SweepSettings, comps: list[AxesCompensation], lams: np.ndarray,
           progress) -> tuple[AxesTrace, ContactVerdict]:
    tr = simulate_axes(testbed, lam=lams, compensation=comps, scenario=settings.scenario,
                       rng=np.random.default_rng(settings.seed), options=settings.options)
    if progress is not None:
        progress(tr.time_s.size)
    return tr, contact_stable(tr.normal_trace())


def axes_sweep(testbed: CoupledTestbed, compensations: dict[str, AxesCompensation], lam_grid, *,
               settings: SweepSettings = DEFAULT_SWEEP, progress: Callable[[int], object] | None = None) -> AxesSweep:
    """Each compensator's largest stable gain (module docstring).

    Parameters
    ----------
    testbed : CoupledTestbed
    compensations : dict
        Name -> :class:`~sysid.teleoperation.coupled_loop.AxesCompensation`.
    lam_grid : array (n,)
        Gains, ascending.
    settings : SweepSettings
        The strike, the noise's seed, the wall, and the rounds of bisection.
    progress : callable, optional
        Called with the ticks of each batch as it finishes.
    """
    settings.scenario.check(for_criterion=True)
    grid = np.asarray(lam_grid, dtype=float)
    if grid.ndim != 1 or grid.size == 0 or np.any(np.diff(grid) <= 0) or grid[0] <= 0:
        raise ParameterError("the gain grid must be positive and ascending")
    names = tuple(compensations)
    tr, v = _judge(testbed, settings, [compensations[nm] for nm in names for _ in grid], np.tile(grid, len(names)),
                   progress)
    stable = v.stable.reshape(len(names), grid.size)
    br = _Brackets({nm: math.nan for nm in names}, {nm: math.inf for nm in names}, {})
    for i, nm in enumerate(names):
        br.update(nm, grid, stable[i], tr, v, i * grid.size)
    k = settings.points
    for _ in range(settings.refine):
        open_ = [nm for nm in names if math.isfinite(br.lo[nm]) and math.isfinite(br.hi[nm])]
        if not open_:
            break
        tries = {nm: np.linspace(br.lo[nm], br.hi[nm], k + 2)[1:-1] for nm in open_}
        tr, v = _judge(testbed, settings, [compensations[nm] for nm in open_ for _ in range(k)],
                       np.concatenate([tries[nm] for nm in open_]), progress)
        for j, nm in enumerate(open_):
            br.update(nm, tries[nm], v.stable[j * k:(j + 1) * k], tr, v, j * k)
    return AxesSweep(grid, names, stable, br.lo, br.hi, {nm: not math.isfinite(br.hi[nm]) for nm in names},
                     br.failure)


@dataclass(frozen=True)
class AxesStudyRequest:
    """What to run (module docstring): ``gains`` for single runs, or ``sweep`` (a gain grid) refined by
    ``refine`` rounds; the strike, the position scale, the wall's kind and the noise's seed."""

    compensators: tuple[str, ...] = AXES_COMPENSATORS
    gains: dict[str, float] | None = None
    sweep: tuple[float, ...] | None = None
    refine: int = 3
    mu: float = 1.0
    scenario: ContactScenario = DEFAULT_CONTACT
    bilateral: bool = False
    seed: int = 1


@dataclass(frozen=True)
class AxesStudyResult:
    """What :func:`run_axes_study` found; absent parts are None.

    Attributes
    ----------
    request : AxesStudyRequest
    testbed : CoupledTestbed
    filter_description : str
        Where the coupled filter came from ("" when no compensator cancels).
    predicted : dict
        Name -> :class:`~sysid.teleoperation.coupled_nyquist.CoupledLimit`: the generalised Nyquist
        limit and each axis's one-axis limit.
    coupling_db : float
        The testbed's coupling (:meth:`sysid.coupled_testbed.CoupledTestbed.coupling_db`).
    sweep : AxesSweep or None
    trace : AxesTrace or None
        The single runs, one per compensator.
    verdict : ContactVerdict or None
        The criterion on the single runs, when they are long enough for it.
    criterion : str
        The stability criterion in words (:mod:`sysid.teleoperation.criterion`).
    """

    request: AxesStudyRequest
    testbed: CoupledTestbed
    filter_description: str
    predicted: dict[str, CoupledLimit]
    coupling_db: float
    sweep: AxesSweep | None = None
    trace: AxesTrace | None = None
    verdict: ContactVerdict | None = None
    criterion: str = CRITERION_TEXT

    @property
    def names(self) -> tuple[str, ...]:
        return self.request.compensators


def run_axes_study(testbed: CoupledTestbed, request: AxesStudyRequest, *, cancel: DiscreteStateSpace | None = None,
                   filter_description: str = "", progress: Callable[[int], object] | None = None) -> AxesStudyResult:
    """Run ``request`` on the N-axis ``testbed`` with the coupled filter ``cancel`` (module docstring).

    Examples
    --------
    >>> from sysid.cancellation.coupled_filter import default_coupled_filter
    >>> from sysid.coupled_testbed import bundled_coupled_testbed
    >>> from sysid.teleoperation.coupled_study import AxesStudyRequest, run_axes_study
    >>> tb = bundled_coupled_testbed("3-axis")
    >>> filt, how = default_coupled_filter(tb)
    >>> result = run_axes_study(tb, AxesStudyRequest(gains={"standard": 2.0}, compensators=("standard",)),
    ...                         cancel=filt.system, filter_description=how)
    >>> bool(result.verdict.stable[0]), round(result.predicted["standard"].coupled.lambda_max, 1)
    (True, 4.1)
    """
    comps = axes_compensations(request.compensators, cancel)
    predicted = {nm: coupled_limit(testbed, mu=request.mu, cancel=c.cancel) for nm, c in comps.items()}
    result = AxesStudyResult(request, testbed, filter_description if cancel is not None else "", predicted,
                             testbed.coupling_db())
    options = AxesOptions(mu=request.mu, bilateral=request.bilateral)
    if request.sweep is not None:
        settings = SweepSettings(scenario=request.scenario, seed=request.seed, options=options, refine=request.refine)
        sw = axes_sweep(testbed, comps, request.sweep, settings=settings, progress=progress)
        return replace(result, sweep=sw)
    if request.gains is None:
        raise ParameterError("give the gains of single runs or a sweep")
    missing = [nm for nm in request.compensators if nm not in request.gains]
    if missing:
        raise ParameterError(f"no gain for {', '.join(missing)}")
    names = request.compensators
    tr = simulate_axes(testbed, lam=[request.gains[nm] for nm in names], compensation=[comps[nm] for nm in names],
                       scenario=request.scenario, rng=np.random.default_rng(request.seed),
                       options=replace(options, names=names))
    if progress is not None:
        progress(tr.time_s.size)
    verdict = contact_stable(tr.normal_trace()) if request.scenario.long_enough else None
    return replace(result, trace=tr, verdict=verdict)
