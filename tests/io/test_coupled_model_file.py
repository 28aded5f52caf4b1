"""The N-axis MODEL.json (read_coupled_model, the reader the coupled filter's export uses) and the N x N
ETFE file: round trips and one-line refusals."""

import json

import numpy as np
import pytest

from sysid.coupled import CoupledModel
from sysid.errors import InputError
from sysid.io.model_file import coupled_model_dict, load_model, read_coupled_model

MODEL = CoupledModel(np.diag([0.1, 0.12, 0.15]), [[3.0, -0.5, 0.0], [-0.5, 4.0, 0.2], [0.0, 0.2, 5.0]],
                     [[2e4, -5e3, 1e3], [-5e3, 2.5e4, -2e3], [1e3, -2e3, 3e4]])


def _write(tmp_path, d, name="model.json"):
    path = tmp_path / name
    path.write_text(json.dumps(d))
    return path


def test_round_trip_keeps_matrices_chains_and_modes(tmp_path):
    d = coupled_model_dict(MODEL, sample_rate_hz=5000.0, delays_s=[2e-4, 0.0, 1e-4], polarity=[1, -1, 1],
                           axis_names=["x", "y", "z"], verdict="good")
    mf = read_coupled_model(_write(tmp_path, d))
    for name in ("mass_matrix", "damping_matrix", "stiffness_matrix"):
        np.testing.assert_array_equal(getattr(mf.model, name), getattr(MODEL, name))  # JSON keeps doubles exactly
    assert mf.delays_s == (2e-4, 0.0, 1e-4) and mf.polarity == (1, -1, 1) and mf.axis_names == ("x", "y", "z")
    assert mf.verdict == "good" and mf.n_axes == 3 and mf.sample_rate_hz == 5000.0
    written = [m["frequency_hz"] for m in d["reduced"]["modes"]]
    assert written == [m.frequency_hz for m in MODEL.modes()]


def test_the_one_axis_reader_names_a_coupled_model(tmp_path):
    path = _write(tmp_path, coupled_model_dict(MODEL, sample_rate_hz=5000.0))
    with pytest.raises(InputError, match="a 3-axis coupled model; this command reads one-axis models"):
        load_model(path)


BAD = {
    "not symmetric": (lambda d: d["reduced"]["stiffness_matrix"][0].__setitem__(1, 0.0), "must be symmetric"),
    "not definite": (lambda d: d["reduced"]["mass_matrix"][0].__setitem__(0, -1.0), "must be positive definite"),
    "wrong shape": (lambda d: d["reduced"]["damping_matrix"].pop(), "must be 3 x 3"),
    "a chain missing": (lambda d: d["reduced"]["chains"].pop(), "list of 3 objects"),
    "negative delay": (lambda d: d["reduced"]["chains"][1].__setitem__("delay_s", -1e-3), "negative"),
    "bad polarity": (lambda d: d["reduced"]["chains"][0].__setitem__("polarity", 2), "polarity must be 1 or -1"),
    "one axis": (lambda d: d.__setitem__("n_axes", 1), "a one-axis model"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_coupled_models_give_one_line_errors(tmp_path, case):
    d = coupled_model_dict(MODEL, sample_rate_hz=5000.0)
    change, fragment = BAD[case]
    change(d)
    path = _write(tmp_path, d)
    with pytest.raises(InputError, match=fragment) as info:
        read_coupled_model(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
