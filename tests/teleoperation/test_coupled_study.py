"""The 3-axis science checks (slow tier): on the oblique wall of the bundled 3-axis testbeds the coupled
cancellation keeps at least 3x the standard stable gain and, on the strongly coupled one, at least 1.5x
the per-axis cancellation; the generalised Nyquist prediction lands within 15 % of the simulated
limit in every case, where the best per-axis prediction misses by more than 30 %."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.cancellation.coupled_filter import default_coupled_filter
from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
from sysid.teleoperation.coupled_study import AxesStudyRequest, run_axes_study
from sysid.teleoperation.scenarios import ContactScenario

# 3 s runs: near the coupled cancellation's limit the impact's ringing decays slowly, and the criterion's
# window of 2 s runs calls gains stable at 3 s unstable (the strong testbed on this grid: 22.4 at 2 s, 26.0 at 3 s
# against 26.8 predicted).
STRIKE = ContactScenario(duration_s=3.0)


def _limits(d: dict) -> tuple[dict, dict, dict]:
    return d["lambda_max"], d["predicted_lambda_max"], d["per_axis_predicted_lambda_max"]


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    """Both testbeds swept: the default one through the library, the strong one through the command."""
    out = {}
    tb = BUNDLED_COUPLED_TESTBEDS["3-axis"]
    filt, how = default_coupled_filter(tb)
    res = run_axes_study(tb, AxesStudyRequest(sweep=tuple(np.geomspace(2.0, 60.0, 10)), scenario=STRIKE),
                         cancel=filt.system, filter_description=how)
    out["3-axis"] = ({nm: res.sweep.lambda_max[nm] for nm in res.names},
                     {nm: res.predicted[nm].coupled.lambda_max for nm in res.names},
                     {nm: [p.lambda_max for p in res.predicted[nm].per_axis] for nm in res.names},
                     {nm: f.mode for nm, f in res.sweep.failure.items()})
    path = tmp_path_factory.mktemp("study") / "strong.json"
    run = CliRunner().invoke(cli, ["run-controller", "--testbed", "3-axis-strong", "--sweep", "2:58:7",
                                   "--json", str(path)])
    assert run.exit_code == 0, run.output
    d = json.loads(path.read_text())
    assert d["scenario"]["duration_s"] == 3.0  # the N-axis default
    out["3-axis-strong"] = (*_limits(d), {nm: f["mode"] for nm, f in d["failure"].items()})
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", list(BUNDLED_COUPLED_TESTBEDS))
def test_generalised_nyquist_within_15_percent_of_simulation_where_per_axis_checks_miss(studies, name):
    sim, pred, per_axis, modes = studies[name]
    for nm in sim:
        assert abs(sim[nm] / pred[nm] - 1) <= 0.15, (nm, sim[nm], pred[nm])
        # the linear loop's instability, not the bounce it cannot predict: at the bisected limit the
        # unstable run grows so slowly that the criterion may call it a limit cycle (both oscillate)
        assert modes[nm] in ("oscillating", "limit cycle"), (nm, modes[nm])
    # the per-axis cancellation: each axis alone sees its own motion cancelled and predicts more than
    # twice the gain the coupled loop keeps
    best = min(abs(p / sim["per-axis"] - 1) for p in per_axis["per-axis"])
    assert best > 0.30, (per_axis["per-axis"], sim["per-axis"])


@pytest.mark.slow
@pytest.mark.parametrize("name", list(BUNDLED_COUPLED_TESTBEDS))
def test_coupled_cancellation_keeps_three_times_the_standard_gain(studies, name):
    sim = studies[name][0]
    assert sim["cancellation"] >= 3 * sim["standard"], sim


@pytest.mark.slow
def test_on_the_strongly_coupled_device_coupled_beats_per_axis_cancellation_by_half_again(studies):
    assert BUNDLED_COUPLED_TESTBEDS["3-axis-strong"].coupling_db() >= -10.0
    sim = studies["3-axis-strong"][0]
    assert sim["cancellation"] >= 1.5 * sim["per-axis"], sim
