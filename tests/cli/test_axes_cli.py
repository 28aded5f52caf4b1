"""The N-axis pipeline on the command line: excite --axes 3, a simulated 3-axis log, fit (the coupled path,
--etfe-out, --axis), verify (text, --json, --min-attenuation), and the one-axis options refused by name."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.io.etfe_file import read_matrix_etfe
from sysid.io.excitation_file import read_excitation
from sysid.io.logs import write_log
from sysid.io.model_file import load_model, read_coupled_model
from tests.identification.coupled_devices import Device, coupled_device, simulate


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """An excitation from the CLI, three trials of it on a 3-axis device coupled at -10 dB, and its fit."""
    d = tmp_path_factory.mktemp("axes")
    r = run("excite", "-o", d / "sweep.h5", "--axes", 3, "--f-start", 200, "--f-stop", 5, "--duration", 1,
            "--tail", 0.5)
    assert r.exit_code == 0, r.output
    exc = read_excitation(d / "sweep.h5")
    rng = np.random.default_rng(8)
    device = Device(coupled_device(-10.0, rng=rng), delays_s=(1e-4, 2e-4, 3e-4))
    write_log(d / "log.h5", {f"t{i}": (exc.force_n, simulate(device, exc.force_n, exc.sample_rate_hz, rng=rng))
                             for i in range(3)}, sample_rate_hz=exc.sample_rate_hz)
    fit = run("fit", d / "log.h5", "-o", d / "model.json", "--etfe-out", d / "etfe.h5")
    return d, device, fit


def test_fit_takes_the_coupled_path(work):
    d, device, fit = work
    assert fit.exit_code == 0, fit.output
    assert "coupled reduced model (coupled+delay)" in fit.output and "verdict: GOOD" in fit.output
    doc = json.loads((d / "model.json").read_text())
    assert doc["n_axes"] == 3 and doc["full"] is None
    assert np.shape(doc["reduced"]["mass_matrix"]) == (3, 3)
    assert [set(m) >= {"frequency_hz", "damping_ratio", "shape"} for m in doc["reduced"]["modes"]] == [True] * 3
    mf = read_coupled_model(d / "model.json")
    np.testing.assert_allclose([m.frequency_hz for m in mf.model.modes()],
                               [m.frequency_hz for m in device.model.modes()], rtol=0.01)  # the modes within 1 %


def test_etfe_out_writes_the_matrix(work):
    d, _, _ = work
    e = read_matrix_etfe(d / "etfe.h5")
    assert e["n_axes"] == 3 and e["response"].shape[1:] == (3, 3) and e["coherence"].shape[1:] == (3,)


def test_verify_reports_coupled_and_per_axis_attenuation(work):
    d, _, _ = work
    r = run("verify", d / "model.json", d / "log.h5", "--json", d / "verify.json")
    assert r.exit_code == 0, r.output
    assert "coupled 1/sigma_max((G - G_hat) G^-1)" in r.output and "per-axis filters" in r.output
    v = json.loads((d / "verify.json").read_text())
    data = v["attenuation"]["data"]
    assert v["n_axes"] == 3 and len(data["coupled"]["per_axis"]) == 3 and len(data["per_axis"]["median"]) == 3
    # the coupled filter leaves less than the per-axis filters, which ignore a -10 dB coupling
    assert data["coupled"]["median"] > 2 * data["diagonal_filter"]["median"]
    assert v["attenuation"]["model"]["coupled"]["median"] is None  # on the model the filter is the model: exact


def test_verify_min_attenuation_fails_with_exit_1(work):
    d, _, _ = work
    r = run("verify", d / "model.json", d / "log.h5", "--min-attenuation", 1e6)
    assert r.exit_code == 1 and "FAIL: data-based median coupled attenuation" in r.output


def test_one_axis_options_are_refused_by_name(work):
    d, _, _ = work
    r = run("fit", d / "log.h5", "-o", d / "other.json", "--loop", "default")
    assert r.exit_code == 2 and "--loop applies to the one-axis fit; the log has 3 axes" in r.output
    r = run("fit", d / "log.h5", "-o", d / "other.json", "--delay-ms", "0.1,0.2")
    assert r.exit_code == 2 and "--delay-ms gives 2 delays for 3 axes" in r.output


def test_axis_fits_one_axis_segment_with_the_one_axis_fit(work):
    d, _, _ = work
    r = run("fit", d / "log.h5", "--axis", "y", "-o", d / "y.json")
    assert r.exit_code == 0, r.output
    mf = load_model(d / "y.json")
    assert mf.reduced is not None and mf.reduced.mass > 0


def test_a_declared_sensor_is_held_and_a_wrong_sign_is_never_good(work):
    """--sensor applies to every axis: a reversed polarity declared for a device wired +1 is held (not
    read from the data), and the model it forces cannot be good."""
    d, _, _ = work
    (d / "sensor.json").write_text('{"gain": -1.0}')
    r = run("fit", d / "log.h5", "-o", d / "reversed.json", "--sensor", d / "sensor.json")
    assert r.exit_code == 0, r.output
    doc = json.loads((d / "reversed.json").read_text())
    assert doc["polarity_source"] == "declared"
    assert [c["polarity"] for c in doc["reduced"]["chains"]] == [-1, -1, -1]
    assert doc["reduced"]["quality"]["verdict"] != "good"
