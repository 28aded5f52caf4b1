"""The N-axis testbed: its bundled files are its values, its reader refuses what it cannot trust, and
the one-axis and N-axis readers name each other's files."""

import json

import numpy as np
import pytest

from cli.common import BUNDLED_AXES_TESTBED_NAMES
from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS, coupled_testbed_from_dict
from sysid.errors import InputError
from sysid.io.coupled_testbed_file import is_coupled_source, load_coupled_testbed
from sysid.io.testbed_file import load_loop, load_testbed
from sysid.testbed import testbed_from_dict
from tests.conftest import DATA


@pytest.mark.parametrize("name", list(BUNDLED_COUPLED_TESTBEDS))
def test_bundled_file_equals_its_values_and_loads_by_name(name):
    path = DATA / f"testbed-{name}.json"
    assert load_coupled_testbed(path) == BUNDLED_COUPLED_TESTBEDS[name]
    assert load_coupled_testbed(name) == BUNDLED_COUPLED_TESTBEDS[name]
    assert is_coupled_source(name) and is_coupled_source(path) and not is_coupled_source("default")
    assert BUNDLED_AXES_TESTBED_NAMES == tuple(BUNDLED_COUPLED_TESTBEDS)


def test_the_strong_variant_is_coupled_at_minus_ten_db_or_more_and_the_default_less():
    """The coupling the done-when asks of the strongly coupled device: off-diagonal peaks at -10 dB of
    the diagonal's or above; the default 3-axis device is moderately coupled (-30 to -10 dB)."""
    assert BUNDLED_COUPLED_TESTBEDS["3-axis-strong"].coupling_db() >= -10.0
    assert -30.0 < BUNDLED_COUPLED_TESTBEDS["3-axis"].coupling_db() < -10.0


def test_the_coupling_figure_is_the_peak_ratio_of_the_entries():
    tb = BUNDLED_COUPLED_TESTBEDS["3-axis"]
    modes = [m.frequency_hz for m in tb.master_model().modes()][-3:]
    f = np.geomspace(0.5 * modes[0], 2 * modes[-1], 20000)
    G = np.abs(tb.motor_response(f)).max(axis=0)
    ref = max(G[i, j] / np.sqrt(G[i, i] * G[j, j]) for i in range(3) for j in range(3) if i != j)
    # a peak sampled on 2000 log-spaced points instead of 20000: within its damping's half-width
    np.testing.assert_allclose(10 ** (tb.coupling_db() / 20), ref, rtol=2e-3)


def _dict(**change):
    d = BUNDLED_COUPLED_TESTBEDS["3-axis"].to_dict()
    for key, value in change.items():
        section, name = key.split("__")
        d[section][name] = value
    return d


@pytest.mark.parametrize("change, message", [
    ({"master__motor_mass": [[0.1, 0.2, 0.0], [0.2, 0.1, 0.0], [0.0, 0.0, 0.1]]}, "positive definite"),
    ({"master__transmission_stiffness": [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}, "symmetric"),
    ({"user__stiffness": [160.0, 160.0]}, "list of 3 numbers"),
    ({"environment__normal": [0.0, 0.0, 0.0]}, "normal is zero"),
    ({"slave__kp": -1.0}, "must be positive"),
])
def test_a_wrong_file_is_refused_naming_the_key(change, message):
    with pytest.raises(InputError, match=message):
        coupled_testbed_from_dict(_dict(**change), source="t.json")


def test_one_axis_and_n_axis_readers_name_each_other(tmp_path):
    with pytest.raises(InputError, match="is a bundled 3-axis testbed"):
        load_testbed("3-axis")
    with pytest.raises(InputError, match="is a bundled 3-axis testbed"):
        load_loop("3-axis-strong")
    with pytest.raises(InputError, match="is an N-axis testbed"):
        testbed_from_dict(BUNDLED_COUPLED_TESTBEDS["3-axis"].to_dict())
    one = tmp_path / "one.json"
    one.write_text((DATA / "testbed.json").read_text())
    with pytest.raises(InputError, match="is a one-axis testbed"):
        load_coupled_testbed(one)
    normal = np.array(json.loads((DATA / "testbed-3-axis.json").read_text())["environment"]["normal"])
    np.testing.assert_allclose(np.linalg.norm(normal), 1.0, rtol=1e-15)
