"""TRACE.h5: what simulate returns comes back from the file unchanged, and a bad file is one clear error."""

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from sysid.errors import InputError, OutputExistsError
from sysid.io.trace_file import read_trace, write_trace
from sysid.teleoperation.compensators import compensation_for
from sysid.teleoperation.scenarios import ContactScenario
from sysid.teleoperation.simulate import SimulationOptions, simulate
from sysid.testbed import DEFAULT_TESTBED


@pytest.fixture(scope="module")
def trace():
    """Three short runs, named out of alphabetical order, one of them faulted (NaN in its force signal)."""
    fs = DEFAULT_TESTBED.loop.rate_hz
    comps = [compensation_for(nm, fs) for nm in ("standard", "damping", "force_filter")]
    return simulate(DEFAULT_TESTBED, lam=np.array([3.0, 5.0, 40.0]), compensation=comps,
                    scenario=ContactScenario(duration_s=0.4), rng=np.random.default_rng(4),
                    options=SimulationOptions(names=("standard", "damping", "force_filter"), fault_at_tick=1500))


def assert_same_trace(a, b):
    assert a.names == b.names
    assert list(a.signals) == list(b.signals)
    for name, x in a.signals.items():
        np.testing.assert_array_equal(b.signals[name], x, err_msg=name)  # NaN where NaN
    for attr in ("time_s", "lam", "fault", "fault_tick", "saturated_ticks", "dissipated_j"):
        x, y = getattr(a, attr), getattr(b, attr)
        np.testing.assert_array_equal(y, x, err_msg=attr)
        assert y.dtype.kind == x.dtype.kind, attr
    for attr in ("wall_m", "hold_start_s", "rate_hz", "force_limit_n"):
        assert getattr(b, attr) == getattr(a, attr), attr


def test_round_trip_is_exact(tmp_path, trace):
    assert np.isnan(trace["sensed_force_n"]).any() and trace.saturated_ticks[2] > 0
    path = tmp_path / "trace.h5"
    write_trace(path, trace, attrs={"command": "test", "lambda": 3.0})
    assert_same_trace(trace, read_trace(path))
    with pytest.raises(OutputExistsError):
        write_trace(path, trace)


def test_a_subset_of_signals_round_trips(tmp_path):
    tr = simulate(DEFAULT_TESTBED.ideal(), lam=4.0, scenario=ContactScenario(duration_s=0.2),
                  record=("slave_position_m", "hand_force_n"), options=SimulationOptions(names=("only",)))
    write_trace(tmp_path / "t.h5", tr)
    back = read_trace(tmp_path / "t.h5")
    assert_same_trace(tr, back)
    assert list(back.signals) == ["slave_position_m", "hand_force_n"]


def test_run_controller_writes_a_trace_the_reader_reads(tmp_path):
    from cli.main import cli

    out = tmp_path / "trace.h5"
    r = CliRunner().invoke(cli, ["run-controller", "--lambda", "3", "--compensators", "standard,damping",
                                 "--duration", "0.3", "-o", str(out)])
    assert r.exit_code == 0, r.output
    tr = read_trace(out)
    assert tr.names == ("standard", "damping") and tr["slave_position_m"].shape == (2, 1500)
    np.testing.assert_array_equal(tr.lam, [3.0, 3.0])


def test_unnamed_runs_are_refused_before_writing(tmp_path):
    tr = simulate(DEFAULT_TESTBED.ideal(), lam=4.0, scenario=ContactScenario(duration_s=0.2))
    with pytest.raises(ValueError, match="distinct, non-empty"):
        write_trace(tmp_path / "t.h5", tr)
    assert not (tmp_path / "t.h5").exists()


def _written(tmp_path, trace):
    path = tmp_path / "trace.h5"
    write_trace(path, trace)
    return path


@pytest.mark.parametrize("damage, message", [
    (lambda h: h.attrs.__setitem__("schema", "teleid-log"), "schema is 'teleid-log'"),
    (lambda h: h.attrs.__setitem__("schema_version", 2), "schema_version 2 is not supported"),
    (lambda h: h.attrs.__delitem__("sample_rate_hz"), "missing root attribute 'sample_rate_hz'"),
    (lambda h: h.attrs.__setitem__("wall_position_m", np.nan), "'wall_position_m' = nan is not a finite number"),
    (lambda h: h.__delitem__("time"), "missing dataset time"),
    (lambda h: h.__delitem__("runs"), "missing group 'runs'"),
    (lambda h: h["runs/damping"].attrs.__delitem__("lambda"), "missing runs/damping attribute 'lambda'"),
    (lambda h: h["runs/damping"].attrs.__setitem__("fault_tick", 2.5), "fault_tick = 2.5 must be a whole number"),
    (lambda h: h["runs/damping/slave_position_m"].attrs.__setitem__("unit", "mm"), "is in 'mm', expected 'm'"),
    (lambda h: h["runs/damping"].__delitem__("hand_force_n"), "runs/damping records"),
])
def test_a_damaged_file_is_one_error_naming_the_field(tmp_path, trace, damage, message):
    path = _written(tmp_path, trace)
    with h5py.File(path, "a") as h:
        damage(h)
    with pytest.raises(InputError, match=message) as exc:
        read_trace(path)
    assert str(path) in str(exc.value)


def test_a_signal_of_another_length_is_refused(tmp_path, trace):
    path = _written(tmp_path, trace)
    with h5py.File(path, "a") as h:
        del h["runs/standard/slave_position_m"]
        h["runs/standard"].create_dataset("slave_position_m", data=np.zeros(10)).attrs["unit"] = "m"
    with pytest.raises(InputError, match="runs/standard/slave_position_m has 10 samples but time has 2000"):
        read_trace(path)


def test_links_to_other_files_are_refused(tmp_path, trace):
    secret = tmp_path / "secret.h5"
    with h5py.File(secret, "w") as h:
        h["x"] = np.ones(2000)
    path = _written(tmp_path, trace)
    with h5py.File(path, "a") as h:
        del h["runs/standard/slave_position_m"]
        h["runs/standard/slave_position_m"] = h5py.ExternalLink(str(secret), "/x")
    with pytest.raises(InputError, match="ExternalLink"):
        read_trace(path)
    with h5py.File(path, "a") as h:
        h["runs/copy"] = h5py.SoftLink("/runs/damping")
    with pytest.raises(InputError, match="'runs/copy' is not a group in this file"):
        read_trace(path)


def test_not_hdf5_and_missing_files_are_one_error(tmp_path):
    (tmp_path / "t.h5").write_text("not hdf5")
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        read_trace(tmp_path / "t.h5")
    with pytest.raises(InputError, match="no such file"):
        read_trace(tmp_path / "absent.h5")


@pytest.mark.parametrize("attribute", ["hold_start_s", "force_limit_n"])
def test_a_file_without_a_root_attribute_is_refused(tmp_path, trace, attribute):
    path = _written(tmp_path, trace)
    with h5py.File(path, "a") as h:
        del h.attrs[attribute]
    with pytest.raises(InputError, match=f"missing root attribute '{attribute}'"):
        read_trace(path)


def test_a_run_without_its_index_or_dissipation_is_refused(tmp_path, trace):
    path = _written(tmp_path, trace)
    with h5py.File(path, "a") as h:
        del h["runs/damping"].attrs["index"]
    with pytest.raises(InputError, match="missing runs/damping attribute 'index'"):
        read_trace(path)
    with h5py.File(path, "a") as h:
        h["runs/damping"].attrs["index"] = 1
        del h["runs/standard"].attrs["dissipated_j"]
    with pytest.raises(InputError, match="missing runs/standard attribute 'dissipated_j'"):
        read_trace(path)
