"""What ``teleid run-controller`` computes: the compensators at hard contact, their stable gains and their price.

:func:`run_study` takes a testbed and a frozen :class:`StudyRequest` and returns a frozen
:class:`StudyResult`, in these stages:

1. the testbed with the requested communication delay, in whole ticks (a note says when the delay
   was rounded), and the named compensators with their tunings
   (:func:`sysid.teleoperation.compensators.compensation_for`);
2. the linear loop's predicted limit of each linear compensator
   (:func:`sysid.teleoperation.gain_sweep.predicted_limits`);
3. either single runs, one per compensator at its own gain (the paper's Fig. 12: by default the
   standard controller at its predicted limit rounded down and every other compensator at three
   times that), or the sweep of the gain grid (:func:`sysid.teleoperation.gain_sweep.sweep`: its
   runs lengthened to what the criterion needs for the slowest crossing the linear loop predicts,
   each limit bisected between the grid's points and confirmed in several strikes; a note says
   when the runs were lengthened and where a compensator is stable again above its limit);
4. with a list of delays, the sweep at each (:func:`sysid.teleoperation.gain_sweep.delay_sweep`);
5. the price of each compensator (:mod:`sysid.teleoperation.transparency`): tracking and felt force
   at the common gain on the noise-free testbed, and the contact figures (force error, settling,
   the passivity controller's dissipation) at the common gain and, after a sweep, at each
   compensator's own largest stable gain, on the testbed as simulated.

The JSON form is :mod:`sysid.io.study_file`'s; the command line prints the summary and writes the
files.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from sysid.errors import ParameterError
from sysid.models import ReducedModel
from sysid.teleoperation.compensators import (
    COMPENSATORS,
    DEFAULT_COMMAND_CUTOFF_HZ,
    DEFAULT_DAMPING_NS_PER_M,
    DEFAULT_FORCE_CUTOFF_HZ,
    Compensation,
    compensation_for,
)
from sysid.teleoperation.criterion import (
    CRITERION_TEXT,
    WINDOW_PERIODS,
    ContactVerdict,
    contact_stable,
    criterion_span_s,
    growth_floor_m,
)
from sysid.teleoperation.device_testbed import filter_device_mismatch, simulation_notes
from sysid.teleoperation.gain_sweep import (
    DelaySweep,
    SweepResult,
    criterion_crossing_hz,
    criterion_scenario,
    delay_sweep,
    predicted_limits,
    sweep,
)
from sysid.teleoperation.internal_loop import StabilityLimit
from sysid.teleoperation.limit_search import max_rounds
from sysid.teleoperation.scenarios import DEFAULT_CONTACT, ContactScenario
from sysid.teleoperation.simulate import SimulationOptions, simulate
from sysid.teleoperation.transparency import ContactFigures, Transparency, contact_figures, transparency
from sysid.testbed import Testbed
from sysid.trace import Trace

__all__ = ["CancellationFilter", "StudyRequest", "StudyResult", "Tunings", "run_study", "study_ticks"]


@dataclass(frozen=True)
class Tunings:
    """The older stabilisers' tunings (paper Sec. 3; defaults in :mod:`sysid.teleoperation.compensators`)."""

    damping_ns_per_m: float = DEFAULT_DAMPING_NS_PER_M
    command_cutoff_hz: float = DEFAULT_COMMAND_CUTOFF_HZ
    force_cutoff_hz: float = DEFAULT_FORCE_CUTOFF_HZ


@dataclass(frozen=True)
class CancellationFilter:
    """The cancellation filter G_hat(z) the study runs: (b, a), where it came from, and the reduced
    model it was made from (to check that it was identified on the testbed's device; None: unknown)."""

    ba: tuple
    description: str
    reduced: ReducedModel | None = None
    source: str = ""  # names the filter in a warning (e.g. its file)


@dataclass(frozen=True)
class StudyRequest:
    """What to run (see the module docstring).

    Attributes
    ----------
    compensators : tuple of str
        Names from :data:`sysid.teleoperation.compensators.COMPENSATORS`.
    gains : dict, optional
        Single runs: the gain of each compensator. None, without ``sweep``: the paper's Fig. 12 gains.
    sweep : tuple of float, optional
        The gain grid of a sweep (ascending).
    delay_sweep_ms : tuple of float, optional
        Communication delays [ms] at which to sweep ``sweep``'s grid again.
    comm_delay_ms : float
        The communication delay each way of the single runs and the sweep [ms].
    mu : float
        Position scale.
    scenario : ContactScenario
        The hand's intended path.
    bilateral : bool
        A wall that also pulls (the linear loop's plant).
    tunings : Tunings
    transparency_lambda : float
        The common gain of the transparency figures.
    measure_transparency : bool
        Whether to measure the transparency figures.
    seed : int
        Seed of the sensor and actuator noise.
    """

    compensators: tuple[str, ...] = COMPENSATORS
    gains: dict[str, float] | None = None
    sweep: tuple[float, ...] | None = None
    delay_sweep_ms: tuple[float, ...] | None = None
    comm_delay_ms: float = 0.0
    mu: float = 1.0
    scenario: ContactScenario = DEFAULT_CONTACT
    bilateral: bool = False
    tunings: Tunings = field(default_factory=Tunings)
    transparency_lambda: float = 4.0
    measure_transparency: bool = True
    seed: int = 1


@dataclass(frozen=True)
class StudyResult:
    """What :func:`run_study` found (see the module docstring); absent parts are None.

    Attributes
    ----------
    request : StudyRequest
    testbed : Testbed
        As simulated: with the communication delay in whole ticks.
    cancellation : CancellationFilter or None
    notes, warnings : tuple of str
        What the user should know (a rounded delay), and what the simulation leaves out or suspects.
    predicted : dict
        Name -> :class:`~sysid.teleoperation.internal_loop.StabilityLimit` of each linear compensator.
    criterion : str
        The stability criterion in words (:mod:`sysid.teleoperation.criterion`).
    gains : dict or None
        The single runs' gains.
    trace : Trace or None
        The single runs (one per compensator, named after it).
    verdict : ContactVerdict or None
        The criterion on the single runs, when they are long enough for it.
    sweep : SweepResult or None
    delay_sweep : DelaySweep or None
    transparency : dict or None
        Name -> :class:`~sysid.teleoperation.transparency.Transparency` at ``transparency_lambda``.
    contact : dict or None
        Name -> :class:`~sysid.teleoperation.transparency.ContactFigures` at ``transparency_lambda``.
    contact_at_limit : dict or None
        Name -> ContactFigures at each compensator's largest stable gain of the sweep (the grid's
        top when the whole grid was stable; absent when none was).
    crossing_hz : float or None
        The slowest crossing the linear loop predicts for the compensators run, which sets the
        criterion's band and window (:func:`sysid.teleoperation.gain_sweep.criterion_crossing_hz`).
    """

    request: StudyRequest
    testbed: Testbed
    cancellation: CancellationFilter | None
    notes: tuple[str, ...]
    warnings: tuple[str, ...]
    predicted: dict[str, StabilityLimit]
    criterion: str = CRITERION_TEXT
    gains: dict[str, float] | None = None
    trace: Trace | None = None
    verdict: ContactVerdict | None = None
    sweep: SweepResult | None = None
    delay_sweep: DelaySweep | None = None
    transparency: dict[str, Transparency] | None = None
    contact: dict[str, ContactFigures] | None = None
    contact_at_limit: dict[str, ContactFigures] | None = None
    crossing_hz: float | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return self.request.compensators

    @property
    def criterion_span_s(self) -> float:
        """What a run needs after the hold starts for the criterion's verdict [s]."""
        return criterion_span_s(self.crossing_hz)


def run_study(testbed: Testbed, request: StudyRequest, *, cancellation: CancellationFilter | None = None,
              progress: Callable[[int], object] | None = None) -> StudyResult:
    """Run ``request`` on ``testbed`` (module docstring).

    Parameters
    ----------
    testbed : Testbed
    request : StudyRequest
    cancellation : CancellationFilter, optional
        Required when a compensator cancels.
    progress : callable, optional
        Called with the number of ticks simulated since its last call; :func:`study_ticks` is the
        total.

    Examples
    --------
    >>> from sysid.teleoperation.controller_study import StudyRequest, run_study
    >>> from sysid.teleoperation.scenarios import ContactScenario
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> strike = ContactScenario(approach_speed_m_s=0.05, press_depth_m=0.005, duration_s=1.2)
    >>> request = StudyRequest(compensators=("standard", "passivity"), sweep=(4.0, 8.0), scenario=strike,
    ...                        measure_transparency=False)
    >>> result = run_study(DEFAULT_TESTBED, request)
    >>> lo, hi = result.sweep.bracket["standard"]  # 4 stable, 8 not: bisected to 2 % between them
    >>> 4.0 <= lo == result.sweep.lambda_max["standard"] < hi <= 1.02 * lo
    True
    >>> round(result.predicted["standard"].lambda_max, 2)
    5.56
    >>> "passivity" in result.predicted  # a time-varying damper has no linear prediction
    False
    """
    tb, notes = _with_comm_delay(testbed, request.comm_delay_ms)
    comps, warnings = _compensations(tb, request, cancellation)
    predicted = predicted_limits(tb, comps, mu=request.mu)
    options = SimulationOptions(mu=request.mu, bilateral=request.bilateral)
    result = StudyResult(request, tb, cancellation, tuple(notes), tuple(warnings), predicted,
                         crossing_hz=criterion_crossing_hz(tb, comps, mu=request.mu))
    if request.sweep is not None:
        grid = np.asarray(request.sweep, dtype=float)
        res = sweep(tb, comps, grid, scenario=request.scenario, rng=np.random.default_rng(request.seed),
                    options=options, progress=progress)
        more = _sweep_notes(request, res.duration_s, res.crossing_hz, {nm: res.stable_again[nm] for nm in res.names},
                            res.bracket)
        result = replace(result, sweep=res, criterion=res.criterion, notes=result.notes + tuple(more))
    else:
        result = _single_runs(result, comps, options, progress)
    if request.delay_sweep_ms is not None:
        delays, more = _delay_samples(request.delay_sweep_ms, tb.loop.rate_hz)
        ds = delay_sweep(tb, comps, np.asarray(request.sweep, dtype=float), delays, scenario=request.scenario,
                         seed=request.seed, options=options, progress=progress)
        result = replace(result, delay_sweep=ds, notes=result.notes + tuple(more) + tuple(_delay_notes(request, ds)))
    if request.measure_transparency:
        result = _price(result, comps, options, progress)
    return result


def study_ticks(testbed: Testbed, request: StudyRequest, *, cancellation: CancellationFilter | None = None) -> int:
    """About how many ticks :func:`run_study` reports to its ``progress`` (``cancellation`` as
    :func:`run_study` takes it): every batch counts its ticks once; a sweep's runs are lengthened
    for the criterion as the sweep will, and its search between the grid's points is counted at its
    most rounds without a failed confirmation (:func:`sysid.teleoperation.limit_search.max_rounds`)."""
    fs = testbed.loop.rate_hz
    ticks = int(round(request.scenario.duration_s * fs))
    if request.sweep is not None:
        tb, _ = _with_comm_delay(testbed, request.comm_delay_ms)
        comps, _ = _compensations(tb, request, cancellation)
        delays = _delay_samples(request.delay_sweep_ms, fs)[0] if request.delay_sweep_ms is not None else []
        testbeds = [tb] + [replace(tb, loop=replace(tb.loop, comm_delay_samples=d)) for d in delays]
        rounds = 1 + max_rounds(np.asarray(request.sweep, dtype=float))
        ticks = sum(rounds * int(round(criterion_scenario(request.scenario, criterion_crossing_hz(
            t, comps, mu=request.mu)).duration_s * fs)) for t in testbeds)
    if request.measure_transparency:  # the transparency batch (default scenarios) and the contact figures'
        lam = request.transparency_lambda
        ticks += int(round(DEFAULT_CONTACT.duration_s * fs))
        if request.sweep is None or not np.any(np.isclose(request.sweep, lam, rtol=1e-12, atol=0)):
            contact = request.scenario if request.scenario.long_enough else DEFAULT_CONTACT
            ticks += int(round(contact.duration_s * fs))
    return ticks


def _samples_of(delay_ms: float, fs_hz: float) -> int:
    """A communication delay in whole ticks, refused when negative or beyond the controller's range."""
    if not (math.isfinite(delay_ms) and delay_ms >= 0):
        raise ParameterError(f"communication delay {delay_ms!r} ms must be a non-negative number")
    return int(round(delay_ms * fs_hz / 1e3))


def _rounding_note(delay_ms: float, samples: int, fs_hz: float) -> str | None:
    simulated = 1e3 * samples / fs_hz
    if abs(simulated - delay_ms) <= 1e-9 * max(delay_ms, 1.0):
        return None
    return (f"communication delay {delay_ms:g} ms is {delay_ms * fs_hz / 1e3:g} ticks at {fs_hz:g} Hz: simulated and "
            f"predicted as {samples} whole ticks ({simulated:g} ms)")


def _with_comm_delay(testbed: Testbed, delay_ms: float) -> tuple[Testbed, list[str]]:
    """The testbed with the communication delay in whole ticks, and a note when it was rounded."""
    fs = testbed.loop.rate_hz
    samples = _samples_of(delay_ms, fs)
    note = _rounding_note(delay_ms, samples, fs)
    tb = replace(testbed, loop=replace(testbed.loop, comm_delay_samples=samples))
    return tb, [] if note is None else [note]


def _lengthened(request: StudyRequest, duration_s: float, crossing_hz: float | None) -> str | None:
    if duration_s <= request.scenario.duration_s:
        return None
    return (f"runs lengthened from {request.scenario.duration_s:g} s to {duration_s:g} s: the stability criterion "
            f"watches {WINDOW_PERIODS} periods of the slowest crossing the linear loop predicts "
            f"({crossing_hz:.3g} Hz) after the impact has settled, to tell a growing oscillation from a bounded one")


def _again(stable_again: dict, bracket: dict, where: str = "") -> list[str]:
    """A note per compensator whose stability is not monotonic in the gain."""
    return [f"{nm}{where}: stable again above its first unstable gain {bracket[nm][1]:.4g}, at "
            + ", ".join(f"{g:.4g}" for g in gains) + " (the limit reported is the first one)"
            for nm, gains in stable_again.items() if gains]


def _sweep_notes(request: StudyRequest, duration_s: float, crossing_hz: float | None, stable_again: dict,
                 bracket: dict) -> list[str]:
    """The sweep's notes: its runs lengthened for the criterion, stability not monotonic in the gain."""
    note = _lengthened(request, duration_s, crossing_hz)
    return ([] if note is None else [note]) + _again(stable_again, bracket)


def _delay_notes(request: StudyRequest, ds: DelaySweep) -> list[str]:
    """The delay sweep's notes: the longest lengthening, and stability not monotonic in the gain."""
    notes = []
    if ds.duration_s and max(ds.duration_s) > request.scenario.duration_s:
        notes.append(f"delay sweep: runs lengthened from {request.scenario.duration_s:g} s to "
                     + ", ".join(f"{t:g} s at {d:g} ms" for d, t in zip(ds.delay_ms, ds.duration_s)
                                 if t > request.scenario.duration_s)
                     + f" (the criterion watches {WINDOW_PERIODS} periods of the slowest predicted crossing)")
    for nm, per_delay in ds.stable_again.items():
        for d, limit, gains in zip(ds.delay_ms, ds.lambda_max[nm], per_delay):
            if gains:
                notes.append(f"{nm} at {d:g} ms: stable again above its limit {limit:.4g}, at "
                             + ", ".join(f"{g:.4g}" for g in gains))
    return notes


def _delay_samples(delays_ms, fs_hz: float) -> tuple[list[int], list[str]]:
    """The sweep's delays in whole ticks, each once, and a note for every rounded one."""
    samples, notes = [], []
    for d in delays_ms:
        s = _samples_of(d, fs_hz)
        note = _rounding_note(d, s, fs_hz)
        if note is not None:
            notes.append(note)
        if s not in samples:
            samples.append(s)
    return samples, notes


def _compensations(tb: Testbed, request: StudyRequest,
                   cancellation: CancellationFilter | None) -> tuple[dict[str, Compensation], list[str]]:
    """The named compensators with their tunings, and the simulation's warnings."""
    warnings = simulation_notes(tb)
    cancels = [nm for nm in request.compensators if nm.startswith("cancellation")]
    if cancels and cancellation is None:
        raise ParameterError(f"{', '.join(cancels)} needs a cancellation filter")
    if cancellation is not None and cancels:
        mismatch = filter_device_mismatch(cancellation.reduced, tb)
        if mismatch:
            warnings.append(f"{cancellation.source or 'the cancellation filter'}: {mismatch}")
    t = request.tunings
    comps = {nm: compensation_for(nm, tb.loop.rate_hz, cancel_ba=None if cancellation is None else cancellation.ba,
                                  damping_ns_per_m=t.damping_ns_per_m, command_cutoff_hz=t.command_cutoff_hz,
                                  force_cutoff_hz=t.force_cutoff_hz)
             for nm in request.compensators}
    return comps, warnings


def _paper_gains(names, predicted: dict[str, StabilityLimit]) -> dict[str, float]:
    """The paper's Fig. 12 comparison: the standard controller at its limit (the predicted one,
    rounded down to a whole gain: where its contact starts to ring) and every other compensator
    at three times that (the paper: lambda 5 against beyond 15)."""
    limit = predicted["standard"].lambda_max if "standard" in predicted else None
    base = math.floor(limit) if limit is not None and math.isfinite(limit) and limit >= 1 else 1.0
    return {nm: float(base if nm == "standard" else 3 * base) for nm in names}


def _single_runs(result: StudyResult, comps: dict[str, Compensation], options: SimulationOptions,
                 progress) -> StudyResult:
    """One run per compensator at its gain (Fig. 12), and the criterion's verdict when long enough."""
    request, names = result.request, result.names
    gains = request.gains if request.gains is not None else _paper_gains(names, result.predicted)
    missing = [nm for nm in names if nm not in gains]
    if missing:
        raise ParameterError(f"no gain for {', '.join(missing)}")
    tr = simulate(result.testbed, lam=np.array([gains[nm] for nm in names]), compensation=[comps[nm] for nm in names],
                  scenario=request.scenario, rng=np.random.default_rng(request.seed),
                  options=replace(options, names=names), progress=progress)
    long_enough = request.scenario.duration_s >= request.scenario.hold_start_s + result.criterion_span_s
    floor = growth_floor_m(result.testbed.slave.encoder_resolution, result.testbed.master.encoder_resolution)
    verdict = contact_stable(tr, crossing_hz=result.crossing_hz, floor_m=floor) if long_enough else None
    return replace(result, gains={nm: float(gains[nm]) for nm in names}, trace=tr, verdict=verdict,
                   criterion=CRITERION_TEXT if verdict is None else verdict.criterion)


def _price(result: StudyResult, comps: dict[str, Compensation], options: SimulationOptions,
           progress) -> StudyResult:
    """The transparency at the common gain, and the contact figures there and at each limit: a
    sweep's own runs where it ran that gain (the same testbed, scenario and noise), else a batch."""
    request, names, tb, res = result.request, result.names, result.testbed, result.sweep
    lam = request.transparency_lambda
    tp = transparency(tb, comps, lam=lam, mu=request.mu, progress=progress)
    at = None if res is None else np.nonzero(np.isclose(res.lam_grid, lam, rtol=1e-12, atol=0))[0]
    if res is not None and at is not None and at.size:
        common = {nm: res.figures[nm][int(at[0])] for nm in names}
    else:
        scenario = criterion_scenario(request.scenario if request.scenario.long_enough else DEFAULT_CONTACT,
                                      result.crossing_hz)
        figures = contact_figures(tb, [(comps[nm], lam) for nm in names], scenario=scenario,
                                  rng=np.random.default_rng(request.seed), options=options, progress=progress,
                                  crossing_hz=result.crossing_hz)
        common = dict(zip(names, figures))
    at_limit = None if res is None else dict(res.figures_at_limit)
    return replace(result, transparency=tp, contact=common, contact_at_limit=at_limit)
