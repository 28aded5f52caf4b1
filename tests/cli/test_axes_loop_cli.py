"""The N-axis commands: record on the 3-axis testbed, run-controller's N-axis study, and what they refuse."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.io.logs import read_log


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def excitation3(tmp_path_factory):
    out = tmp_path_factory.mktemp("axes") / "exc3.h5"
    res = invoke("excite", "--axes", 3, "--duration", 0.5, "--f-start", 100, "--f-stop", 5, "--tail", 0.3, "-o", out)
    assert res.exit_code == 0, res.output
    return out


def test_record_on_the_3_axis_testbed_writes_an_n_axis_log(tmp_path, excitation3):
    out = tmp_path / "log.h5"
    res = invoke("record", "-e", excitation3, "-o", out, "--testbed", "3-axis", "--trials", 2)
    assert res.exit_code == 0, res.output
    assert "3 axes" in res.output and "coupling -15.7 dB" in res.output
    rec = read_log(out)
    assert rec.n_axes == 3 and rec.n_trials == 2
    force, x = rec.trials[0].force, rec.trials[0].output
    seg = force.shape[0] // 3
    first = slice(0, seg)  # axis 0 pushed alone: every axis moves, the others through the coupling
    assert np.all(force[first, 1:] == 0) and np.all(np.ptp(x[first], axis=0) > 2e-6)
    assert rec.attrs["testbed"] == "3-axis"


def test_record_refuses_an_excitation_of_the_wrong_axes(tmp_path, excitation3):
    one = tmp_path / "one.h5"
    assert invoke("excite", "--duration", 0.5, "-o", one).exit_code == 0
    res = invoke("record", "-e", one, "-o", tmp_path / "log.h5", "--testbed", "3-axis")
    assert res.exit_code == 1 and "teleid excite --axes 3" in res.output
    res = invoke("record", "-e", excitation3, "-o", tmp_path / "log1.h5")
    assert res.exit_code == 1 and "an excitation for 3 axes" in res.output
    res = invoke("record", "-e", excitation3, "-o", tmp_path / "log3.h5", "--testbed", "3-axis", "--plot", "f.png")
    assert res.exit_code == 2


def test_run_controller_prints_and_writes_the_n_axis_predictions(tmp_path):
    out = tmp_path / "study.json"
    res = invoke("run-controller", "--testbed", "3-axis-strong", "--lambdas", "standard=2,cancellation=6",
                 "--compensators", "standard,cancellation", "--duration", 1.2, "--json", out)
    assert res.exit_code == 0, res.output
    assert "coupling -8.1 dB" in res.output and "no stability verdict" in res.output
    d = json.loads(out.read_text())
    assert d["n_axes"] == 3 and d["lambdas"] == {"standard": 2.0, "cancellation": 6.0}
    assert d["stable"] == {"standard": None, "cancellation": None}
    from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
    from sysid.teleoperation.coupled_nyquist import coupled_limit

    ref = coupled_limit(BUNDLED_COUPLED_TESTBEDS["3-axis-strong"])
    assert d["predicted_lambda_max"]["standard"] == pytest.approx(ref.coupled.lambda_max, rel=1e-12)
    assert d["per_axis_predicted_lambda_max"]["standard"] == pytest.approx([p.lambda_max for p in ref.per_axis],
                                                                          rel=1e-12)


def test_run_controller_takes_a_coupled_filter_and_refuses_what_an_n_axis_loop_has_not(tmp_path):
    from sysid.cancellation.coupled_filter import default_coupled_filter
    from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
    from sysid.io.coupled_filter_file import write_coupled_filter

    path = tmp_path / "coupled.json"
    write_coupled_filter(path, default_coupled_filter(BUNDLED_COUPLED_TESTBEDS["3-axis"])[0])
    res = invoke("run-controller", "--testbed", "3-axis", "--filter", path, "--lambda", 3, "--duration", 1.2,
                 "--compensators", "per-axis")
    assert res.exit_code == 0 and f"cancellation filter: {path}" in res.output, res.output
    for extra in (["--damping", 3], ["--delay-sweep", "0:5:5", "--sweep", "1:2:1"], ["--plot", "f.png"]):
        res = invoke("run-controller", "--testbed", "3-axis", "--lambda", 3, *extra)
        assert res.exit_code == 2, res.output
    res = invoke("run-controller", "--testbed", "3-axis", "--compensators", "damping", "--lambda", 3)
    assert res.exit_code == 2 and "standard, cancellation, per-axis" in res.output  # a usage error


def test_one_axis_commands_name_an_n_axis_testbed_and_filter(tmp_path, data_dir):
    res = invoke("fit", data_dir / "paper-testbed.h5", "-o", tmp_path / "m.json", "--loop", "3-axis")
    assert res.exit_code == 1 and "is a bundled 3-axis testbed" in res.output, res.output
    from sysid.cancellation.coupled_filter import default_coupled_filter
    from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
    from sysid.io.coupled_filter_file import write_coupled_filter

    path = tmp_path / "coupled.json"
    write_coupled_filter(path, default_coupled_filter(BUNDLED_COUPLED_TESTBEDS["3-axis"])[0])
    res = invoke("run-controller", "--filter", path, "--lambda", 2, "--duration", 1, "--compensators", "cancellation")
    assert res.exit_code == 1 and "is an N-axis filter" in res.output, res.output


def _coupled_model_file(path, verdict="good"):
    from sysid.coupled import CoupledModel
    from sysid.io.model_file import coupled_model_dict

    model = CoupledModel(np.diag([0.12, 0.10, 0.14]), [[2.0, -0.3, 0.0], [-0.3, 2.0, -0.3], [0.0, -0.3, 2.0]],
                         [[18000.0, -300.0, -150.0], [-300.0, 15000.0, -300.0], [-150.0, -300.0, 21000.0]])
    d = coupled_model_dict(model, sample_rate_hz=5000.0, delays_s=[0.00123, 0.0, 0.0004], verdict=verdict)
    path.write_text(json.dumps(d))
    return model


def test_export_of_an_n_axis_model_writes_the_coupled_filter_and_its_header(tmp_path):
    from sysid.cancellation.coupled_filter import coupled_filter
    from sysid.io.coupled_filter_file import load_coupled_filter
    from tests.conftest import chain_of

    model = _coupled_model_file(tmp_path / "m.json")
    res = invoke("export", tmp_path / "m.json", "-o", tmp_path / "f.json", "--c-header", tmp_path / "cancel3.h",
                 "--loop-rate", 4000)
    assert res.exit_code == 0, res.output
    assert "3 axes" in res.output and "at 4000 Hz (the loop rate given)" in res.output
    filt = load_coupled_filter(tmp_path / "f.json")
    ref = coupled_filter(model, 4000.0, chains=[chain_of(delay_s=t) for t in (0.00123, 0.0, 0.0004)])
    np.testing.assert_array_equal(filt.system.A, ref.system.A)
    np.testing.assert_array_equal(filt.system.B, ref.system.B)
    assert "cancel3_step(cancel3_t *f, const double force[3], double x_hat[3])" in (tmp_path / "cancel3.h").read_text()
    res = invoke("export", tmp_path / "m.json", "-o", tmp_path / "g.json", "--without-delay")
    assert res.exit_code == 0 and [c.delay_s for c in load_coupled_filter(tmp_path / "g.json").chains] == [0.0] * 3


def test_export_gates_a_poor_coupled_model_and_refuses_one_axis_outputs(tmp_path):
    _coupled_model_file(tmp_path / "m.json", verdict="poor")
    res = invoke("export", tmp_path / "m.json", "-o", tmp_path / "f.json")
    assert res.exit_code == 1 and "--accept-poor" in res.output
    res = invoke("export", tmp_path / "m.json", "-o", tmp_path / "f.json", "--accept-poor")
    assert res.exit_code == 0 and "used because of --accept-poor" in res.output
    for extra in (["--mat", tmp_path / "f.mat"], ["--prewarp-hz", 70]):
        res = invoke("export", tmp_path / "m.json", "-o", tmp_path / "h.json", "--accept-poor", *extra)
        assert res.exit_code == 2, res.output
