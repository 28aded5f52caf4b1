"""A compensator's largest stable gain does not depend on how it was searched: a grid of step 1, one
of step 3, and runs three times as long find it within 10 %, for every compensator at 0, 10 and
20 ms of communication delay each way (sysid.teleoperation.gain_sweep, limit_search, criterion).
The check is here; ``test_search_independence_{0,10,20}ms.py`` run it at each delay, in three files
so that the slow tier's workers share them (about a minute of CPU each).

Before the criterion told growth from a bounded oscillation and the sweep bisected between its
grid's gains, the passivity controller's limit at 10 ms was 2, 40 or 55 depending on the search:
a 0.2 um ripple at lambda 3 ended the step-1 grid.
"""

from dataclasses import replace

import numpy as np

from sysid.cancellation.filter_design import default_cancellation_filter
from sysid.teleoperation.compensators import COMPENSATORS, compensation_for
from sysid.teleoperation.gain_sweep import sweep
from sysid.teleoperation.scenarios import ContactScenario
from sysid.testbed import DEFAULT_TESTBED

TB = DEFAULT_TESTBED
FS = TB.loop.rate_hz
SEARCHES = {"step 1": (np.arange(1.0, 60.01, 1.0), 2.0), "step 3": (np.arange(1.0, 60.01, 3.0), 2.0),
            "6 s runs": (np.arange(1.0, 60.01, 1.0), 6.0)}


__all__ = ["assert_the_searches_agree"]


def assert_the_searches_agree(delay_ms: float) -> None:
    """Every compensator's stable gain at this delay from the three searches, within 10 %."""
    tb = replace(TB, loop=replace(TB.loop, comm_delay_samples=int(round(delay_ms * FS / 1e3))))
    cancel = default_cancellation_filter(TB)[0]
    comps = {nm: compensation_for(nm, FS, cancel_ba=cancel) for nm in COMPENSATORS}
    found = {}
    for name, (grid, duration) in SEARCHES.items():
        res = sweep(tb, comps, grid, scenario=ContactScenario(duration_s=duration), rng=np.random.default_rng(1))
        found[name] = np.array([res.lambda_max[nm] for nm in COMPENSATORS])
    assert np.all(np.isfinite(found["step 1"])), found
    for name in ("step 3", "6 s runs"):
        # 10 %: the figure the search is asked to reproduce; the bisection's resolution is 2 % and a
        # bounce's onset varies over 16-18 with the strike's noise (limit_search's module docstring).
        # A grid topped at 58 (step 3) against 60 for a compensator stable over both is 3.4 %.
        np.testing.assert_allclose(found[name], found["step 1"], rtol=0.1, err_msg=f"{delay_ms} ms, {name} "
                                   f"against step 1: {dict(zip(COMPENSATORS, found[name]))}")
