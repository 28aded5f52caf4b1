"""The ETFE file: written by `teleid fit --etfe-out`, read back into the same FrequencyResponse."""

from dataclasses import fields

import h5py
import numpy as np
import pytest

from sysid.errors import InputError
from sysid.frequency_response import FrequencyResponse
from sysid.identification.etfe import etfe
from sysid.io.etfe_file import read_etfe, write_etfe
from sysid.simulated_rig import simulate_master
from sysid.testbed import DEFAULT_TESTBED
from tests.conftest import FS, sweep


def assert_same(a: FrequencyResponse, b: FrequencyResponse):
    # the records' own spectra are the fits' (held-out prediction), not part of the ETFE file
    for f in (f for f in fields(FrequencyResponse) if f.compare):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            # HDF5 stores the doubles as they are: bit for bit, NaN coherence included.
            np.testing.assert_array_equal(x, y, err_msg=f.name)
            assert x.dtype == y.dtype, f.name
        else:
            assert x == y and type(x) is type(y), f.name


@pytest.fixture(scope="module")
def paper_etfe():
    F = np.tile(sweep(), (2, 1))
    return etfe(F, simulate_master(DEFAULT_TESTBED.ideal(), F, FS), FS)


def test_round_trip_of_the_paper_protocol(tmp_path, paper_etfe):
    write_etfe(tmp_path / "e.h5", paper_etfe, attrs={"command": "teleid fit"})
    assert_same(read_etfe(tmp_path / "e.h5"), paper_etfe)


def test_round_trip_keeps_every_option(tmp_path, rng):
    # A periodic record, the h1 estimator, log smoothing, a velocity output and band-limited sampling:
    # every field that is not the default survives.
    period = rng.standard_normal(500)
    F = np.tile(period, 8)
    v = np.gradient(simulate_master(DEFAULT_TESTBED.ideal(), F, FS)) * FS
    fr = etfe(F, v, FS, output_kind="velocity", estimator="h1", smooth=3, log_smooth=True, intersample="bl")
    assert fr.leakage == "periodic" and fr.n_periods > 0 and fr.output_kind == "velocity"
    write_etfe(tmp_path / "e.h5", fr)
    assert_same(read_etfe(tmp_path / "e.h5"), fr)


def test_fit_etfe_out_reads_back(tmp_path):
    from click.testing import CliRunner

    from cli.main import cli
    from tests.conftest import DATA

    res = CliRunner().invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(tmp_path / "m.json"),
                                   "--etfe-out", str(tmp_path / "e.h5")])
    assert res.exit_code == 0, res.output
    fr = read_etfe(tmp_path / "e.h5")
    assert fr.n_trials == 3 and fr.leakage == "transient" and fr.record_samples == 15000


def _rewrite(path, fr, mutate):
    write_etfe(path, fr)
    with h5py.File(path, "a") as h5:
        mutate(h5)
    return path


@pytest.mark.parametrize("mutate, fragment", [
    (lambda h5: h5.attrs.__setitem__("schema", "teleid-log"), "schema is 'teleid-log', expected 'teleid-etfe'"),
    (lambda h5: h5.attrs.__setitem__("schema_version", 2), "schema_version 2 is not supported"),
    (lambda h5: h5.__delitem__("phase"), "missing dataset /phase"),
    (lambda h5: (h5.__delitem__("response"), h5.create_dataset("response", data=np.ones(5))),
     "response: expected complex samples"),
    (lambda h5: (h5.__delitem__("coherence"), h5.create_dataset("coherence", data=np.ones(5))),
     "coherence has 5 values but f_hz has"),
    (lambda h5: h5.attrs.__setitem__("leakage", "magic"), "leakage = 'magic' is not one of"),
    (lambda h5: h5.attrs.__setitem__("sample_rate_hz", -1.0), "sample_rate_hz = -1.0 must be positive"),
    (lambda h5: h5.attrs.__setitem__("n_trials", 1.5), "'n_trials' = 1.5 must be a whole number"),
])
def test_bad_files_are_refused_naming_file_and_field(tmp_path, paper_etfe, mutate, fragment):
    path = _rewrite(tmp_path / "bad.h5", paper_etfe, mutate)
    with pytest.raises(InputError) as exc:
        read_etfe(path)
    assert str(path) in str(exc.value) and fragment in str(exc.value)


@pytest.mark.parametrize("key", ["n_periods", "period_samples", "record_samples", "output_kind", "intersample",
                                 "input_power"])
def test_every_field_is_required(tmp_path, paper_etfe, key):
    def drop(h5):
        del (h5 if key == "input_power" else h5.attrs)[key]

    path = _rewrite(tmp_path / "short.h5", paper_etfe, drop)
    with pytest.raises(InputError) as exc:
        read_etfe(path)
    missing = "missing dataset /input_power" if key == "input_power" else f"missing root attribute {key!r}"
    assert str(exc.value) == f"{path}: {missing}"


def test_missing_and_non_hdf5_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_etfe(tmp_path / "none.h5")
    (tmp_path / "x.h5").write_text("not hdf5")
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        read_etfe(tmp_path / "x.h5")
