"""``teleid fit --sensor`` and ``--delay-ms``: what the user knows of the chain is held fixed, recorded,
and kept where it belongs (the device's delay in the filter, the sensor's factors out of it).

data/realistic-rig.h5 is recorded on data/testbed-realistic.json: a velocity sensor AC-coupled at
0.5 Hz (order 1) behind 1.2 ms of latency and a 400 Hz drive pole.
"""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.signal import freqz

from cli.main import cli
from tests.conftest import DATA

LOG = DATA / "realistic-rig.h5"


def _fit(tmp_path, *extra, name="model.json"):
    out = tmp_path / name
    res = CliRunner().invoke(cli, ["fit", str(LOG), "--model", "reduced", "-o", str(out), *map(str, extra)])
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text()), res.output


def _export(tmp_path, model_name="model.json"):
    out = tmp_path / "filter.json"
    res = CliRunner().invoke(cli, ["export", str(tmp_path / model_name), "-o", str(out), "--accept-poor"])
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def sensor_fit(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sensor")
    (tmp / "sensor.json").write_text(json.dumps({"output_kind": "velocity", "highpass_hz": 0.5, "highpass_order": 1}))
    model, output = _fit(tmp, "--sensor", tmp / "sensor.json")
    return tmp, model, output


def test_a_declared_delay_is_held_and_carried_by_the_filter(tmp_path):
    model, output = _fit(tmp_path, "--delay-ms", 1.2)
    red = model["reduced"]
    assert red["delay_s"] == pytest.approx(1.2e-3, abs=1e-15)  # given, not fitted
    assert "delay" not in red["structure"].split("+")
    assert "delay_s" not in red["chain_uncertainties"]
    assert red["quality"]["verdict"] == "good"
    filt = _export(tmp_path)
    assert filt["delay_s"] == pytest.approx(1.2e-3, abs=1e-15) and filt["chain"]["delay_in_filter"]


def test_a_declared_sensor_high_pass_is_held_recorded_and_left_out_of_the_filter(sensor_fit):
    tmp, model, _ = sensor_fit
    red = model["reduced"]
    assert red["sensor_highpass"] == {"hz": 0.5, "order": 1}
    assert "highpass" not in red["structure"].split("+")  # declared: not a factor the search fits
    assert model["sensor"]["highpass_hz"] == 0.5
    assert red["quality"]["verdict"] == "good"
    filt = _export(tmp)
    assert filt["chain"]["sensor_highpass"] == {"hz": 0.5, "order": 1}
    # The filter predicts the device's motion, without the sensor's AC coupling: at 0.3 Hz it is the
    # reduced model's static compliance 1/k (the high-pass would halve it there).
    _, h = freqz(filt["b"], filt["a"], worN=[0.3], fs=filt["sample_rate_hz"])
    k = red["parameters"]["stiffness"]
    assert abs(h[0]) * k == pytest.approx(1.0, rel=0.02)


def test_a_declared_sensor_matches_the_one_the_search_finds_undeclared(sensor_fit, tmp_path):
    _, declared, _ = sensor_fit
    found, _ = _fit(tmp_path)
    # undeclared, the search fits the AC coupling below the band (the testbed's 0.5 Hz, order 1)
    assert found["reduced"]["sensor_highpass"]["order"] == 1
    assert found["reduced"]["sensor_highpass"]["hz"] == pytest.approx(0.5, rel=0.1)
    assert declared["reduced"]["resonance_hz"] == pytest.approx(found["reduced"]["resonance_hz"], rel=1e-3)


def test_a_declared_polarity_is_not_questioned_and_a_wrong_one_is_never_good(tmp_path):
    (tmp_path / "sensor.json").write_text(json.dumps({"output_kind": "velocity", "gain": -1.0}))
    model, output = _fit(tmp_path, "--sensor", tmp_path / "sensor.json")
    assert model["polarity_source"] == "declared" and model["reduced"]["polarity"] == -1
    assert model["reduced"]["quality"]["verdict"] != "good"  # the rig is wired +1: no model predicts it
    assert np.isfinite(model["reduced"]["resonance_hz"])
