"""The search for each compensator's largest stable gain between a grid's points
(sysid.teleoperation.limit_search): first on verdicts given by a rule, where the answer is known,
then on the simulated loop against the Nyquist limit."""

import math

import numpy as np
import pytest

from sysid.teleoperation.compensators import STANDARD
from sysid.teleoperation.criterion import ContactVerdict
from sysid.teleoperation.gain_sweep import sweep
from sysid.teleoperation.internal_loop import lambda_max
from sysid.teleoperation.limit_search import (
    RESOLUTION,
    STRIKES,
    Outcome,
    SearchPlan,
    max_rounds,
    search_limits,
)
from sysid.teleoperation.scenarios import ContactScenario
from sysid.teleoperation.simulate import SimulationOptions
from sysid.teleoperation.transparency import ContactFigures
from sysid.testbed import DEFAULT_TESTBED
from sysid.trace import Trace

PLAN = SearchPlan(DEFAULT_TESTBED, {}, ContactScenario(), SimulationOptions(), None, (None,) * STRIKES)


def judged_by(rule):
    """A stand-in for run_cases: each (compensator, gain, strike) is stable when ``rule`` says so;
    it counts the rounds it was asked for."""
    calls = []

    def run(plan, cases):
        cases = tuple(cases)
        calls.append(len(cases))
        n = len(cases)
        ok = np.array([bool(rule(nm, g, s)) for nm, g, s in cases])
        tr = Trace(time_s=np.arange(100) / 5000.0, signals={"slave_position_m": np.zeros((n, 100))},
                   lam=np.array([g for _, g, _ in cases]), names=("",) * n, fault=np.zeros(n, bool),
                   fault_tick=np.full(n, -1), saturated_ticks=np.zeros(n, int), dissipated_j=np.zeros(n),
                   wall_m=0.0, hold_start_s=0.0, rate_hz=5000.0, force_limit_n=20.0)
        v = ContactVerdict(stable=ok, max_gap_m=np.zeros(n), oscillation_rms_m=np.where(ok, 1e-7, 1e-5),
                           growth_rate_per_s=np.zeros(n), motion=np.full(n, "bounded"), saturated_share=np.zeros(n),
                           window_s=(0.0, 0.02), crossing_hz=40.0, band_hz=20.0)
        figures = tuple(ContactFigures(g, 0.0, 0.0, 0.0, bool(o)) for (_, g, _), o in zip(cases, ok))
        return Outcome(cases, tr, v, figures)

    run.calls = calls
    return run


def limits(rule, grid, names=("a",)):
    run = judged_by(rule)
    grid = np.asarray(grid, dtype=float)
    first = run(PLAN, [(nm, float(g), 0) for nm in names for g in grid])
    return search_limits(PLAN, grid, names, first, run=run), run.calls


@pytest.mark.parametrize("grid", [np.arange(1.0, 20.1, 1.0), np.arange(1.0, 20.1, 3.0), np.geomspace(1.0, 20.0, 9)])
def test_the_limit_is_the_highest_gain_every_strike_holds_to_the_resolution_whatever_the_grid(grid):
    """Strike s holds up to 7.3 + 0.2 s, except strike 5, which fails from 7.0: the limit is just under
    7.0, within the resolution (2 % of it, or the grid's step if finer), from any grid; the failure
    reported is the bracket's upper end."""
    lim, calls = limits(lambda nm, g, s: g < (7.0 if s == 5 else 7.3 + 0.2 * s), grid)
    a = lim["a"]
    assert a.lambda_max < 7.0 <= a.bracket[1]
    # the bracket is no wider than its resolution: 2 % of the limit (the grids' steps are coarser)
    assert a.bracket[1] - a.bracket[0] <= RESOLUTION * a.lambda_max * (1 + 1e-9)
    assert a.failure is not None and a.failure.lam == a.bracket[1] and a.figures.lam == a.lambda_max
    assert a.stable_again == ()
    assert len(calls) - 1 <= max_rounds(grid) + 1  # the bisections, and one step down from a strike's failure


def test_stability_that_returns_above_the_limit_is_reported_and_does_not_raise_it():
    """Stable below 5 and again in 9-11 in every strike: the limit is just under 5 and the island is
    reported, from a grid that has three of its gains and from one that has only 10."""
    rule = lambda nm, g, s: g < 5.0 or 9.0 <= g <= 11.0  # noqa: E731
    for grid, island in ((np.arange(1.0, 20.1, 1.0), (9.0, 10.0, 11.0)), (np.arange(1.0, 20.1, 3.0), (10.0,))):
        a = limits(rule, grid)[0]["a"]
        assert 5.0 * (1 - RESOLUTION) <= a.lambda_max < 5.0
        assert a.stable_again == island


def test_a_limit_one_strike_calls_stable_is_stepped_down_from():
    """Strike 0 (the grid's) holds up to 12, strike 3 only to 8: the grid's 12 is not the limit; the
    search steps down to 8 and bisects there. Two compensators are searched in the same rounds."""
    rule = lambda nm, g, s: g < (8.0 if (nm == "b" and s == 3) else 12.0)  # noqa: E731
    lim, calls = limits(rule, np.arange(1.0, 20.1, 1.0), names=("a", "b"))
    assert 12.0 * (1 - RESOLUTION) <= lim["a"].lambda_max < 12.0
    assert 8.0 * (1 - RESOLUTION) <= lim["b"].lambda_max < 8.0
    assert lim["b"].failure.lam <= 8.0 + 1e-12
    assert all(c > 0 for c in calls)


def test_no_stable_gain_and_a_whole_stable_grid():
    lim = limits(lambda nm, g, s: nm == "top", np.arange(1.0, 5.1, 1.0), names=("none", "top"))[0]
    assert math.isnan(lim["none"].lambda_max) and lim["none"].failure.lam == 1.0
    assert lim["top"].lambda_max == 5.0 and lim["top"].bracket[1] == math.inf and lim["top"].failure is None


def test_on_the_linear_plant_a_coarse_and_a_fine_grid_bisect_to_the_nyquist_limit():
    """The noise-free testbed on a wall that also pulls is the linear loop: the standard loop's limit
    is the Nyquist prediction (5.56, at the structural mode). A grid of step 3 and one of step 1 put it
    within their resolution, 2 %, of each other and within 3 % of the prediction: the bisection's 2 %
    and the criterion's growth tolerance, 0.25 /s, which this loop reaches under 1 % above its limit
    (measured 5.59 and 5.60, failing at 5.69 and 5.70 by growing at 0.33 and 0.36 /s)."""
    tb = DEFAULT_TESTBED.ideal()
    pred = lambda_max(tb.master_model(), tb).lambda_max
    strike = ContactScenario(start_gap_m=1e-6)
    found = [sweep(tb, {"standard": STANDARD}, grid, scenario=strike, options=SimulationOptions(bilateral=True))
             for grid in (np.arange(1.0, 10.1, 3.0), np.arange(2.0, 10.1, 1.0))]
    coarse, fine = (r.lambda_max["standard"] for r in found)
    np.testing.assert_allclose(coarse, fine, rtol=RESOLUTION)  # two bisections of one transition
    np.testing.assert_allclose([coarse, fine], pred, rtol=0.03)
    assert all(r.failure["standard"].mode == "oscillating" for r in found)  # growing, below the 3 um tolerance
    assert found[0].strikes == 1  # a noise-free testbed has one strike
