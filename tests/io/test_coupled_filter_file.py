"""The N-axis FILTER.json: it round-trips the filter exactly, and a wrong file is refused by name."""

import json

import numpy as np
import pytest

from sysid.cancellation.coupled_filter import coupled_filter
from sysid.coupled import CoupledModel
from sysid.errors import InputError
from sysid.io.coupled_filter_file import load_coupled_filter, write_coupled_filter
from sysid.io.filter_file import load_filter, write_filter
from sysid.sampled import DiscreteFilter
from tests.conftest import chain_of

FS = 5000.0


@pytest.fixture
def filt():
    model = CoupledModel(np.diag([0.12, 0.10, 0.14]), [[2.0, -0.3, 0.0], [-0.3, 2.0, -0.3], [0.0, -0.3, 2.0]],
                         [[18000.0, -300.0, -150.0], [-300.0, 15000.0, -300.0], [-150.0, -300.0, 21000.0]])
    chains = (chain_of(delay_s=0.00123, drive_pole_hz=400.0), chain_of(),
              chain_of(delay_s=0.0004))
    return coupled_filter(model, FS, chains=chains)


def test_round_trip_is_exact(tmp_path, filt, rng):
    path = tmp_path / "filter.json"
    d = write_coupled_filter(path, filt, provenance={"command": "test"})
    back = load_coupled_filter(path)
    for key in "ABCD":
        # json writes repr() of every double, which reads back to the same double
        np.testing.assert_array_equal(getattr(back.system, key), getattr(filt.system, key))
    u = rng.standard_normal((200, 3))
    np.testing.assert_array_equal(back.lsim(u), filt.lsim(u))
    assert d["n_axes"] == 3 and d["method"] == "zoh" and d["schema"] == "teleid-filter"
    assert [c["delay_samples"] for c in d["chains"]] == pytest.approx([6.15, 0.0, 2.0])
    assert [m["frequency_hz"] for m in d["reduced"]["modes"]] == pytest.approx(
        [m.frequency_hz for m in filt.model.modes()])
    assert [c.delay_s for c in back.chains] == [0.00123, 0.0, 0.0004]
    np.testing.assert_array_equal(back.model.stiffness_matrix, filt.model.stiffness_matrix)


def _broken(tmp_path, filt, change) -> str:
    path = tmp_path / "filter.json"
    write_coupled_filter(path, filt, force=True)
    d = json.loads(path.read_text())
    change(d)
    path.write_text(json.dumps(d))
    return str(path)


def test_a_wrong_file_is_refused_naming_what_is_wrong(tmp_path, filt):
    def unstable(d):
        d["state_space"]["A"][0][0] = 1.5

    def short(d):
        d["state_space"]["B"] = d["state_space"]["B"][:-1]

    def nan(d):
        d["state_space"]["C"][0][0] = "NaN"

    for change, message in ((unstable, "outside the unit circle"), (short, "state_space.B must be"),
                            (nan, r"state_space.C\[0\]\[0\]")):
        with pytest.raises(InputError, match=message):
            load_coupled_filter(_broken(tmp_path, filt, change))


def test_each_reader_names_the_other_kind_of_filter(tmp_path, filt):
    coupled = tmp_path / "coupled.json"
    write_coupled_filter(coupled, filt)
    with pytest.raises(InputError, match="is an N-axis filter"):
        load_filter(coupled)
    one = tmp_path / "one.json"
    write_filter(one, DiscreteFilter([0.0, 1e-6, 1e-6], [1.0, -1.9, 0.95], FS))
    with pytest.raises(InputError, match="is a one-axis filter"):
        load_coupled_filter(one)
