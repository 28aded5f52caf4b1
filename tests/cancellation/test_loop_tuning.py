"""``fit --loop`` tunes for the filter export will make, prewarped or not, and says which."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.cancellation.filter_design import discretize_reduced
from sysid.cancellation.loop_tuning import tune_reduced_for_loop
from sysid.errors import ParameterError
from sysid.io.testbed_file import load_testbed
from sysid.teleoperation.internal_loop import Compensation, default_grid, lambda_max
from tests.conftest import DATA

N_GRID = 400  # a coarse loop grid keeps each tuning near 2 s; the default is 2500


@pytest.fixture(scope="module")
def testbed():
    return load_testbed(DATA / "testbed.json")


def test_tuning_evaluates_the_prewarped_filter_it_records(paper_fit, testbed):
    _, _, full, band_fit = paper_fit
    rate = testbed.loop.rate_hz
    plain = tune_reduced_for_loop(band_fit, full, testbed, n_grid=N_GRID)
    warped = tune_reduced_for_loop(band_fit, full, testbed, prewarp_hz=72.0, n_grid=N_GRID)
    assert plain.tuned_for_loop["prewarp_hz"] is None and warped.tuned_for_loop["prewarp_hz"] == 72.0
    # The reported nominal limit is that of the filter export makes with --prewarp-hz 72: the same
    # lambda_max on the same grid, to its own rounding.
    grid = default_grid(rate, n=N_GRID)
    filt = discretize_reduced(warped.model, rate, prewarp_hz=72.0)
    nominal = lambda_max(full.model, testbed, compensation=Compensation(cancel_ba=filt.ba), f_hz=grid).lambda_max
    np.testing.assert_allclose(warped.tuned_for_loop["lambda_max_nominal"], nominal, rtol=1e-12)
    # And the prewarp matters: the tuning moves the model (measured 0.11186 -> 0.11194 kg, 6e-4; the
    # optimum is flat in the mass, so the size of the move is not the point, only that it is far
    # beyond the search's own tolerance), and the same model without prewarp is another loop.
    assert abs(warped.model.mass / plain.model.mass - 1) > 1e-5
    unwarped = discretize_reduced(warped.model, rate)
    other = lambda_max(full.model, testbed, compensation=Compensation(cancel_ba=unwarped.ba), f_hz=grid).lambda_max
    assert other != pytest.approx(nominal, rel=1e-6)


def test_tuning_refuses_a_prewarp_above_the_loops_nyquist(paper_fit, testbed):
    _, _, full, band_fit = paper_fit
    with pytest.raises(ParameterError, match=r"prewarp_hz = 2600\.0 must be below Nyquist \(2500 Hz"):
        tune_reduced_for_loop(band_fit, full, testbed, prewarp_hz=2600.0, n_grid=N_GRID)


def test_cli_records_the_prewarp_and_export_warns_when_it_differs(tmp_path):
    runner = CliRunner()
    model = tmp_path / "tuned.json"
    res = runner.invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(model), "--loop",
                              str(DATA / "testbed.json"), "--prewarp-hz", "72"])
    assert res.exit_code == 0, res.output
    assert json.loads(model.read_text())["reduced"]["tuned_for_loop"]["prewarp_hz"] == 72.0
    res = runner.invoke(cli, ["export", str(model), "-o", str(tmp_path / "same.json"), "--prewarp-hz", "72"])
    assert res.exit_code == 0 and "warning" not in res.output
    res = runner.invoke(cli, ["export", str(model), "-o", str(tmp_path / "default.json")])
    assert res.exit_code == 0 and "warning" not in res.output  # by default the tuning's prewarp
    assert json.loads((tmp_path / "default.json").read_text())["prewarp_hz"] == 72.0
    res = runner.invoke(cli, ["export", str(model), "-o", str(tmp_path / "plain.json"), "--prewarp-hz", "0"])
    assert res.exit_code == 0, res.output
    assert ("warning: " + str(model) + " was tuned (fit --loop) for a Tustin filter prewarped at 72 Hz; this one "
            "is without prewarp") in res.output and "(export with --prewarp-hz 72)" in res.output


def test_export_of_a_model_tuned_without_prewarp_warns_about_a_prewarp(tmp_path):
    from sysid.io.model_file import model_dict
    from sysid.models import ReducedModel
    from sysid.testbed import DEFAULT_TESTBED

    reduced = ReducedModel(mass=0.12, damping=5.4, stiffness=24_500.0)
    d = model_dict(DEFAULT_TESTBED.master_model(), reduced, sample_rate_hz=5000.0, reduced_verdict="good")
    d["reduced"]["tuned_for_loop"] = {"testbed": "x.json"}  # written before the key existed: no prewarp
    model = tmp_path / "m.json"
    model.write_text(json.dumps(d))
    runner = CliRunner()
    res = runner.invoke(cli, ["export", str(model), "-o", str(tmp_path / "f.json"), "--prewarp-hz", "100"])
    assert res.exit_code == 0 and "for a Tustin filter without prewarp; this one is prewarped at 100 Hz" in res.output
    res = runner.invoke(cli, ["export", str(model), "-o", str(tmp_path / "g.json")])
    assert res.exit_code == 0 and "warning" not in res.output


@pytest.mark.parametrize("args, message", [
    (["--prewarp-hz", "72"], "--prewarp-hz says which filter --loop tunes for; it needs --loop"),
    (["--loop", str(DATA / "testbed.json"), "--prewarp-hz", "3000"], "prewarp_hz = 3000.0 must be below Nyquist"),
])
def test_cli_refuses_a_prewarp_it_cannot_use_before_fitting(tmp_path, args, message):
    res = CliRunner().invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(tmp_path / "m.json"), *args])
    assert res.exit_code in (1, 2) and message in res.output
    assert not (tmp_path / "m.json").exists()


def test_the_tuned_verdict_weighs_what_the_datas_residual_does_to_the_loop(paper_fit, testbed):
    """With the data the model was fitted to, the loop predicted through the data's response keeps the
    model's stable gain (measured 84.25 against 84.37) and the verdict carries over; against the
    response of a device whose structural mode lies 8 % lower (the tuned filter, which over-estimates
    the master near its mode, now cuts the loop there), the data's prediction falls far below the
    model's and the tuned model is poor."""
    from dataclasses import replace

    from sysid.identification.etfe import etfe_from_recording
    from sysid.io.logs import read_log
    from sysid.simulated_rig import simulate_master

    _, fr, full, band_fit = paper_fit
    tuned = tune_reduced_for_loop(band_fit, full, testbed, n_grid=N_GRID, data=fr)
    t = tuned.tuned_for_loop
    assert t["lambda_max_nominal_data"] >= 0.9 * t["lambda_max_nominal_model_on_data"]
    assert tuned.quality.verdict == band_fit.quality.verdict == "good"

    stiffer = replace(testbed, master=replace(testbed.master,
                                              transmission_stiffness=0.85 * testbed.master.transmission_stiffness))
    rec = read_log(DATA / "paper-testbed.h5")
    F = np.array([tr.force for tr in rec.trials])
    X = simulate_master(stiffer, F, rec.sample_rate_hz, rng=np.random.default_rng(0))
    other = etfe_from_recording(replace(rec, trials=tuple(replace(tr, output=x) for tr, x in zip(rec.trials, X))))
    worse = tune_reduced_for_loop(band_fit, full, testbed, n_grid=N_GRID, data=other)
    w = worse.tuned_for_loop
    assert w["lambda_max_nominal_data"] < 0.9 * w["lambda_max_nominal_model_on_data"]
    assert worse.quality.verdict == "poor" and "lowers the predicted stable gain" in worse.quality.reason
