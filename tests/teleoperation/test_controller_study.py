"""run-controller's study: the communication delay in whole ticks, the delay sweep's JSON, the price figures."""

import json

import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.errors import InputError
from sysid.io.study_file import STUDY_SCHEMA, read_study
from sysid.teleoperation.compensators import Compensation, compensation_for
from sysid.teleoperation.transparency import contact_figures
from sysid.testbed import DEFAULT_TESTBED

SHORT = ["--duration", "1.2", "--approach-speed", "0.05", "--press-depth", "0.005"]  # the criterion's window fits


def run(*args):
    res = CliRunner().invoke(cli, ["run-controller", *map(str, args)])
    assert res.exit_code == 0, res.output
    return res


def test_the_delay_sweep_json_has_the_stated_shape():
    from sysid.io.study_file import study_dict
    from sysid.teleoperation.controller_study import StudyRequest, run_study
    from sysid.teleoperation.scenarios import ContactScenario

    strike = ContactScenario(approach_speed_m_s=0.05, press_depth_m=0.005, duration_s=1.2)
    # The noise-free testbed (one strike) and gains 2 % apart: the grid is its own bracket, no search
    request = StudyRequest(compensators=("standard", "passivity"), sweep=(2.0, 2.04), delay_sweep_ms=(0.0, 2.1),
                           scenario=strike, measure_transparency=False)
    d = study_dict(run_study(DEFAULT_TESTBED.ideal(), request), {"command": "test"})
    assert d["schema"] == STUDY_SCHEMA and d["comm_delay_samples"] == 0
    # {compensator: [[delay_ms, lambda_max], ...]}; 2.1 ms is 10.5 ticks at 5 kHz, simulated as 10 (2 ms)
    assert set(d["lambda_max_vs_delay"]) == {"standard", "passivity"}
    assert [row[0] for row in d["lambda_max_vs_delay"]["standard"]] == [0.0, 2.0]
    assert all(len(row) == 2 for rows in d["lambda_max_vs_delay"].values() for row in rows)
    assert set(d["predicted_lambda_max_vs_delay"]) == {"standard"}  # the linear compensators only
    (d0, p0), (d2, p2) = d["predicted_lambda_max_vs_delay"]["standard"]
    # 10 ticks each way turn the structural mode's crossing: the limit rises to 6.77 (test_simulate's
    # eigenvalues agree); 25 ticks lower it to 4.31
    assert (d0, d2) == (0.0, 2.0) and p0 == d["predicted_lambda_max"]["standard"]
    assert p2 == pytest.approx(6.77, abs=0.01)
    assert d["delay_sweep"]["delay_samples"] == [0, 10]
    assert any("2.1 ms is 10.5 ticks" in note and "10 whole ticks (2 ms)" in note for note in d["notes"])
    # 10 ticks each way still cross at the structural mode (70 Hz): 1.2 s leave the criterion its window
    assert d["delay_sweep"]["duration_s"] == [1.2, 1.2] and not any("lengthened" in note for note in d["notes"])
    assert d["predicted_lambda_max"]["passivity"] is None  # no linear prediction


@pytest.mark.slow
def test_run_controller_writes_the_delay_sweep_and_the_price(tmp_path):
    out = tmp_path / "delays.json"
    res = run("--compensators", "standard,passivity", "--sweep", "2:6:2", "--delay-sweep", "0:2.1:2.1",
              *SHORT, "--json", out)
    d = read_study(out)
    assert [row[0] for row in d["lambda_max_vs_delay"]["passivity"]] == [0.0, 2.0]
    assert "note: communication delay 2.1 ms is 10.5 ticks" in res.output
    assert "largest stable gain against the communication delay" in res.output
    assert "at each one's largest stable gain" in res.output
    # the price at the common gain and at each compensator's own limit
    assert set(d["transparency_contact"]["passivity"]) == {"lambda", "force_error_rms", "settling_s",
                                                            "dissipated_j", "stable"}
    for nm, fig in d["transparency_at_lambda_max"].items():
        assert fig["lambda"] == d["lambda_max"][nm]
    assert d["transparency_contact"]["standard"]["dissipated_j"] == 0.0


def test_a_communication_delay_is_simulated_and_predicted_in_whole_ticks(tmp_path):
    out = tmp_path / "r.json"
    res = run("--compensators", "standard", "--lambda", "2", "--comm-delay-ms", "1.1", "--duration", "0.3",
              "--json", out)
    d = json.loads(out.read_text())
    assert d["comm_delay_samples"] == 6 and d["comm_delay_ms"] == pytest.approx(1.2)  # 5.5 ticks: round half even
    assert "note: communication delay 1.1 ms is 5.5 ticks at 5000 Hz" in res.output
    plain = tmp_path / "p.json"
    run("--compensators", "standard", "--lambda", "2", "--duration", "0.3", "--json", plain)
    assert d["predicted_lambda_max"]["standard"] < json.loads(plain.read_text())["predicted_lambda_max"]["standard"]
    res = CliRunner().invoke(cli, ["run-controller", "--delay-sweep", "0:5:5"])
    assert res.exit_code == 2 and "--delay-sweep needs --sweep" in res.output
    res = CliRunner().invoke(cli, ["run-controller", "--sweep", "1:4:1", "--delay-sweep", "5:0:1"])
    assert res.exit_code == 2 and "0 <= LO <= HI" in res.output  # an empty range is a usage error


def test_a_results_file_of_another_schema_is_refused(tmp_path):
    (tmp_path / "x.json").write_text(json.dumps({"schema": "teleid-model", "schema_version": 1}))
    with pytest.raises(InputError, match="expected 'teleid-controller-study'"):
        read_study(tmp_path / "x.json")


def test_the_force_error_is_zero_for_a_true_display_and_one_for_none(rng):
    """In the hold the hand feels what the motor displays; a display of -lam Fs gives it lam Fc
    within a few per cent (the sensor's noise and the hand's own damping), and a display that shows
    nothing (K_lam = 0: stable because it never lets the force through) gives it nothing: error 1."""
    fs = DEFAULT_TESTBED.loop.rate_hz
    nothing = Compensation(force_filter_ba=([0.0], [1.0]))
    true, blind = contact_figures(DEFAULT_TESTBED, [(compensation_for("standard", fs), 4.0), (nothing, 4.0)], rng=rng)
    assert true.force_error_rms < 0.05 and true.stable and true.settling_s < 0.5
    assert blind.stable and abs(blind.force_error_rms - 1.0) < 0.02
    assert true.dissipated_j == blind.dissipated_j == 0.0
