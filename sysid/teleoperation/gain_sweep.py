"""Sweeps of the force-feedback gain: each compensator's largest stable gain, at one communication delay or many.

:func:`sweep` runs every (compensator, gain) pair of a grid in one batch of
:func:`sysid.teleoperation.simulate.simulate` and applies the stability criterion of
:mod:`sysid.teleoperation.criterion`; :func:`predicted_limits` gives the linear loop's answer to
compare with (:mod:`sysid.teleoperation.internal_loop`); :func:`delay_sweep` repeats both at each of
several communication delays. What a stabiliser costs is measured in
:mod:`sysid.teleoperation.transparency`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from sysid.teleoperation.compensators import Compensation
from sysid.teleoperation.criterion import Failure, contact_stable, failure_of
from sysid.teleoperation.internal_loop import StabilityLimit, lambda_max
from sysid.teleoperation.scenarios import DEFAULT_CONTACT, ContactScenario
from sysid.teleoperation.simulate import DEFAULT_OPTIONS, SimulationOptions, simulate
from sysid.teleoperation.transparency import CONTACT_SIGNALS, ContactFigures, contact_figures_of
from sysid.testbed import Testbed

__all__ = ["DelaySweep", "SweepResult", "delay_sweep", "predicted_limits", "sweep"]


def predicted_limits(testbed: Testbed, compensations: dict[str, Compensation], *,
                     mu: float = 1.0) -> dict[str, StabilityLimit]:
    """lambda_max of each named linear compensation from the linear loop
    (:func:`sysid.teleoperation.internal_loop.lambda_max`), on the testbed's true master, with the
    same discrete delays and filters as the simulation. A compensation with the passivity
    controller (a damper that varies from tick to tick: no transfer function) has none, and is left
    out."""
    master = testbed.master_model()
    return {name: lambda_max(master, testbed, mu=mu, compensation=c) for name, c in compensations.items()
            if not c.passivity}


@dataclass(frozen=True)
class SweepResult:
    """Each compensator's verdicts over the gain grid (rows in the order of ``names``)."""

    lam_grid: np.ndarray
    names: tuple[str, ...]
    stable: np.ndarray  # (n_compensators, n_lambda) bool
    max_gap_m: np.ndarray
    oscillation_rms_m: np.ndarray
    lambda_max: dict[str, float]  # largest grid gain below the first unstable one (nan: none stable)
    censored: dict[str, bool]  # True when every gain of the grid was stable (the limit lies above)
    criterion: str
    failure: dict[str, Failure] = field(default_factory=dict)  # its first unstable run (absent if none)
    figures: dict[str, tuple[ContactFigures, ...]] = field(default_factory=dict)  # per gain of the grid


def sweep(
    testbed: Testbed,
    compensations: dict[str, Compensation],
    lam_grid,
    *,
    scenario: ContactScenario = DEFAULT_CONTACT,
    rng: np.random.Generator | None = None,
    options: SimulationOptions = DEFAULT_OPTIONS,
    progress: Callable[[int], object] | None = None,
) -> SweepResult:
    """Largest stable gain of each compensator: every (compensator, lambda) pair in one batch run.

    Parameters
    ----------
    testbed : Testbed
    compensations : dict
        Name -> :class:`~sysid.teleoperation.compensators.Compensation`.
    lam_grid : array (n,)
        Force-feedback gains, ascending.
    scenario : ContactScenario
        The strike; it must leave the criterion its window after the hold starts.
    rng : numpy Generator
        Noise source (required when the testbed has noise); every run sees the same noise.
    options : SimulationOptions
        The position scale and the wall's kind (a wall that also pulls: the linear loop's plant);
        the runs' names are the sweep's own.
    progress : callable, optional
        Called with the number of ticks done since its last call.

    Returns
    -------
    SweepResult

    Notes
    -----
    The simulated limit of a compensator is lambda_max = lam_grid[j - 1], j the first gain that
    :func:`~sysid.teleoperation.criterion.contact_stable` calls unstable; islands of stability
    above a failure do not count. ``failure`` says how that first unstable run failed
    (:func:`~sysid.teleoperation.criterion.failure_of`), ``figures`` what each run costs
    (:func:`~sysid.teleoperation.transparency.contact_figures_of`).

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
    names = tuple(compensations)
    lam = np.tile(lam_grid, len(names))
    comps = [compensations[nm] for nm in names for _ in lam_grid]
    tr = simulate(testbed, lam=lam, compensation=comps, scenario=scenario, rng=rng, record=CONTACT_SIGNALS,
                  options=replace(options, names=None), progress=progress)
    v = contact_stable(tr)
    figures = contact_figures_of(testbed, tr, v)
    shape = (len(names), lam_grid.size)
    stable = v.stable.reshape(shape)
    lmax, cens, fail = {}, {}, {}
    for i, nm in enumerate(names):
        bad = np.nonzero(~stable[i])[0]
        first = bad[0] if bad.size else lam_grid.size
        lmax[nm] = float(lam_grid[first - 1]) if first > 0 else float("nan")
        cens[nm] = bool(first == lam_grid.size)
        if bad.size:
            fail[nm] = failure_of(tr, v, i * lam_grid.size + first)
    per_compensator = {nm: tuple(figures[i * lam_grid.size:(i + 1) * lam_grid.size]) for i, nm in enumerate(names)}
    return SweepResult(lam_grid, names, stable, v.max_gap_m.reshape(shape), v.oscillation_rms_m.reshape(shape),
                       lmax, cens, v.criterion, fail, per_compensator)


@dataclass(frozen=True)
class DelaySweep:
    """Each compensator's largest stable gain at each communication delay (see :func:`delay_sweep`)."""

    delay_ms: tuple[float, ...]  # the delays simulated: whole ticks each way
    delay_samples: tuple[int, ...]
    lambda_max: dict[str, tuple[float, ...]]  # per delay (nan: no gain of the grid stable)
    censored: dict[str, tuple[bool, ...]]  # per delay: stable over the whole grid
    predicted: dict[str, tuple[float, ...]]  # the linear compensators' predicted limits per delay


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
    each of ``delay_samples`` in turn (one batch per delay).

    Every delay's runs see the same noise (a generator seeded with ``seed`` each time: common random
    numbers), so the limits differ by the delay, not by the draw.
    """
    fs = testbed.loop.rate_hz
    sims: dict[str, list[float]] = {nm: [] for nm in compensations}
    cens: dict[str, list[bool]] = {nm: [] for nm in compensations}
    pred: dict[str, list[float]] = {nm: [] for nm, c in compensations.items() if not c.passivity}
    for d in delay_samples:
        tb = replace(testbed, loop=replace(testbed.loop, comm_delay_samples=int(d)))
        res = sweep(tb, compensations, lam_grid, scenario=scenario, rng=np.random.default_rng(seed), options=options,
                    progress=progress)
        for nm in compensations:
            sims[nm].append(res.lambda_max[nm])
            cens[nm].append(res.censored[nm])
        for nm, lim in predicted_limits(tb, compensations, mu=options.mu).items():
            pred[nm].append(lim.lambda_max)
    return DelaySweep(tuple(1e3 * int(d) / fs for d in delay_samples), tuple(int(d) for d in delay_samples),
                      {nm: tuple(v) for nm, v in sims.items()}, {nm: tuple(v) for nm, v in cens.items()},
                      {nm: tuple(v) for nm, v in pred.items()})
