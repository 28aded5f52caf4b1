"""The log format: round trips, every bad input with a one-line error, hostile files, fuzzing."""

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sysid.errors import InputError, TeleidError
from sysid.io.logs import read_log, write_csv_trial, write_log
from sysid.io.recording import MIN_SAMPLES

FS = 5000.0
N = 500


def _trials(rng, n_trials=2, n=N):
    return {f"t{i}": (rng.standard_normal(n), rng.standard_normal(n) * 1e-3) for i in range(n_trials)}


def _write_raw_log(path, *, attrs=None, trials=None, drop=()):
    """A log written with h5py directly, so tests can break any part of the format."""
    base = {"schema": "teleid-log", "schema_version": 1, "sample_rate_hz": FS,
            "position_unit": "m", "force_unit": "N"}
    base.update(attrs or {})
    with h5py.File(path, "w") as h5:
        for k, v in base.items():
            if k not in drop:
                h5.attrs[k] = v
        g = h5.create_group("trials")
        for name, datasets in (trials or {}).items():
            t = g.create_group(name)
            for k, v in datasets.items():
                t.create_dataset(k, data=v)


def test_hdf5_round_trip(tmp_path, rng):
    trials = _trials(rng, 3)
    path = tmp_path / "log.h5"
    write_log(path, trials, sample_rate_hz=FS, attrs={"seed": 7, "command": "teleid record"})
    rec = read_log(path)
    assert rec.sample_rate_hz == FS and rec.n_trials == 3
    assert rec.position_unit == "m" and rec.force_unit == "N" and rec.output_kind == "position"
    assert [t.name for t in rec.trials] == ["t0", "t1", "t2"]
    for t in rec.trials:
        np.testing.assert_array_equal(t.force, trials[t.name][0])
        np.testing.assert_array_equal(t.output, trials[t.name][1])
    assert rec.attrs["seed"] == 7 and rec.attrs["command"] == "teleid record"
    with h5py.File(path) as h5:
        assert h5.attrs["schema"] == "teleid-log" and h5.attrs["schema_version"] == 1


def test_trials_read_in_name_order(tmp_path, rng):
    trials = {name: (rng.standard_normal(N), rng.standard_normal(N)) for name in ["b", "c", "a"]}
    write_log(tmp_path / "log.h5", trials, sample_rate_hz=FS)
    assert [t.name for t in read_log(tmp_path / "log.h5").trials] == ["a", "b", "c"]


def test_csv_round_trip_and_rate_from_time(tmp_path, rng):
    f, x = rng.standard_normal(N), rng.standard_normal(N)
    t = np.arange(N) / 2000.0
    write_csv_trial(tmp_path / "a.csv", t, f, x)
    write_csv_trial(tmp_path / "b.csv", t, f, x)
    rec = read_log([tmp_path / "a.csv", tmp_path / "b.csv"])
    assert rec.n_trials == 2 and rec.sample_rate_hz == pytest.approx(2000.0, rel=1e-12)
    np.testing.assert_array_equal(rec.trials[0].force, f)
    np.testing.assert_array_equal(rec.trials[0].output, x)


@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
def test_csv_output_kind_follows_column_name(tmp_path, rng, kind):
    t = np.arange(N) / FS
    write_csv_trial(tmp_path / "v.csv", t, rng.standard_normal(N), rng.standard_normal(N), output_kind=kind)
    assert read_log(tmp_path / "v.csv").output_kind == kind


def test_csv_foreign_names_and_rate(tmp_path, rng):
    path = tmp_path / "foreign.csv"
    rows = "\n".join(f"{a!r},{b!r}" for a, b in zip(rng.standard_normal(N).tolist(), rng.standard_normal(N).tolist(), strict=True))
    path.write_text("u [V],y [m]\n" + rows + "\n")
    rec = read_log(path, input_name="u", output_name="y", rate_hz=1000.0)
    assert rec.sample_rate_hz == 1000.0 and rec.n_trials == 1
    with pytest.raises(InputError, match="missing column 'time'"):
        read_log(path, input_name="u", output_name="y")


def _csv(path, text):
    path.write_text(text)
    return path


def _csv_rows(n=N, dt=1 / FS, bad=None):
    lines = ["time,force,position"]
    for i in range(n):
        lines.append(f"{i * dt!r},{float(np.sin(i))!r},{float(np.cos(i))!r}")
    if bad:
        bad(lines)
    return "\n".join(lines) + "\n"


def _set(lines, i, text):
    lines[i] = text


CSV_CASES = {
    "empty file": ("", "empty file"),
    "header only": ("time,force,position\n", "no data rows"),
    "missing column": ("time,force\n" + "\n".join(f"{i},{i}" for i in range(N)), "missing column 'position'"),
    "non-numeric": (_csv_rows(bad=lambda L: _set(L, 17, "0.1,abc,0.2")), "non-numeric value in column 'force' at line 18"),
    "nan": (_csv_rows(bad=lambda L: _set(L, 5, f"{4 / FS!r},nan,0.1")), "NaN or infinite"),
    "infinite": (_csv_rows(bad=lambda L: _set(L, 5, f"{4 / FS!r},0.1,inf")), "NaN or infinite"),
    "non-uniform time": (_csv_rows(bad=lambda L: _set(L, 10, f"{9.5 / FS!r},0.1,0.1")), "time is not uniform"),
    "decreasing time": (_csv_rows(bad=lambda L: _set(L, 10, "0.0,0.1,0.1")), "time does not increase"),
    "too few samples": (_csv_rows(n=MIN_SAMPLES - 1), f"too few (at least {MIN_SAMPLES}"),
    "ragged rows": (_csv_rows(bad=lambda L: _set(L, 3, "0.1,0.2")), "malformed CSV"),
}


@pytest.mark.parametrize("case", sorted(CSV_CASES))
def test_bad_csv_gives_one_line_error_naming_file(tmp_path, case):
    text, fragment = CSV_CASES[case]
    path = _csv(tmp_path / "bad.csv", text)
    with pytest.raises(InputError) as info:
        read_log(path)
    msg = str(info.value)
    assert fragment in msg and str(path) in msg and "\n" not in msg


def _good(n=N):
    return {"force": np.ones(n), "position": np.zeros(n)}


HDF5_CASES = {
    "wrong schema": (dict(attrs={"schema": "nwb"}, trials={"a": _good()}), "schema is 'nwb'"),
    "missing schema": (dict(drop=("schema",), trials={"a": _good()}), "missing root attribute 'schema'"),
    "schema version": (dict(attrs={"schema_version": 9}, trials={"a": _good()}), "schema_version 9 is not supported"),
    "missing rate": (dict(drop=("sample_rate_hz",), trials={"a": _good()}), "missing root attribute 'sample_rate_hz'"),
    "bad unit": (dict(attrs={"position_unit": "furlong"}, trials={"a": _good()}), "position_unit = 'furlong' is not one of m, rad"),
    "no trials": (dict(trials={}), "holds no trials"),
    "missing dataset": (dict(trials={"a": {"force": np.ones(N)}}), "missing dataset trials/a/position"),
    "2-D dataset": (dict(trials={"a": {"force": np.ones((N, 2)), "position": np.ones(N)}}), "expected a 1-D dataset"),
    "different lengths": (dict(trials={"a": {"force": np.ones(N), "position": np.ones(N + 1)}}), "force has 500 samples but position has 501"),
    "nan sample": (dict(trials={"a": {"force": np.r_[np.ones(N - 1), np.nan], "position": np.ones(N)}}), "NaN or infinite"),
    "string dataset": (dict(trials={"a": {"force": np.array([b"x"] * N), "position": np.ones(N)}}), "expected numeric samples"),
    "too few samples": (dict(trials={"a": _good(10)}), "too few"),
}


@pytest.mark.parametrize("case", sorted(HDF5_CASES))
def test_bad_hdf5_gives_one_line_error_naming_file(tmp_path, case):
    kwargs, fragment = HDF5_CASES[case]
    path = tmp_path / "bad.h5"
    _write_raw_log(path, **kwargs)
    with pytest.raises(InputError) as info:
        read_log(path)
    msg = str(info.value)
    assert fragment in msg and str(path) in msg and "\n" not in msg


def test_unreadable_files(tmp_path, rng):
    with pytest.raises(InputError, match="no such file"):
        read_log(tmp_path / "nope.h5")
    (tmp_path / "empty.h5").write_bytes(b"")
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        read_log(tmp_path / "empty.h5")
    (tmp_path / "random.h5").write_bytes(rng.bytes(4096))
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        read_log(tmp_path / "random.h5")
    write_log(tmp_path / "good.h5", _trials(rng), sample_rate_hz=FS)
    data = (tmp_path / "good.h5").read_bytes()
    (tmp_path / "trunc.h5").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="trunc.h5"):
        read_log(tmp_path / "trunc.h5")
    with pytest.raises(InputError, match="unknown log format"):
        read_log(tmp_path / "good.txt") if (tmp_path / "good.txt").write_text("x") else None


def test_trials_at_different_rates_are_refused(tmp_path, rng):
    write_log(tmp_path / "a.h5", _trials(rng), sample_rate_hz=5000.0)
    write_log(tmp_path / "b.h5", _trials(rng), sample_rate_hz=4000.0)
    with pytest.raises(InputError, match="sample rate 4000 Hz differs from 5000 Hz"):
        read_log([tmp_path / "a.h5", tmp_path / "b.h5"])


# ----------------------------------------------------------------------------------- hostile files


def test_external_link_is_not_followed(tmp_path, rng):
    secret = tmp_path / "secret.h5"
    with h5py.File(secret, "w") as h5:
        h5["position"] = np.ones(N)
    path = tmp_path / "hostile.h5"
    _write_raw_log(path, trials={"a": {"force": np.ones(N)}})
    with h5py.File(path, "a") as h5:
        h5["trials/a/position"] = h5py.ExternalLink(str(secret), "/position")
    with pytest.raises(InputError, match="ExternalLink"):
        read_log(path)


def test_soft_link_trials_group_is_refused(tmp_path):
    path = tmp_path / "soft.h5"
    _write_raw_log(path, trials={"a": _good()})
    with h5py.File(path, "a") as h5:
        h5["trials/b"] = h5py.SoftLink("/trials/a")
    with pytest.raises(InputError, match="trials/b is not a group in this file"):
        read_log(path)


def test_external_raw_storage_is_refused(tmp_path):
    raw = tmp_path / "raw.bin"
    np.ones(N).tofile(raw)
    path = tmp_path / "ext.h5"
    _write_raw_log(path, trials={"a": {"force": np.ones(N)}})
    with h5py.File(path, "a") as h5:
        h5["trials/a"].create_dataset("position", shape=(N,), dtype="f8", external=[(str(raw), 0, N * 8)])
    with pytest.raises(InputError, match="external raw storage"):
        read_log(path)


def test_virtual_dataset_is_refused(tmp_path):
    src = tmp_path / "src.h5"
    with h5py.File(src, "w") as h5:
        h5["x"] = np.ones(N)
    path = tmp_path / "vds.h5"
    _write_raw_log(path, trials={"a": {"force": np.ones(N)}})
    layout = h5py.VirtualLayout(shape=(N,), dtype="f8")
    layout[:] = h5py.VirtualSource(str(src), "x", shape=(N,))
    with h5py.File(path, "a") as h5:
        h5["trials/a"].create_virtual_dataset("position", layout)
    with pytest.raises(InputError, match="virtual dataset"):
        read_log(path)


def test_huge_declared_size_refused_before_allocation(tmp_path):
    path = tmp_path / "huge.h5"
    _write_raw_log(path, trials={"a": {"force": np.ones(N)}})
    with h5py.File(path, "a") as h5:
        # Chunked and never written: the file is tiny but declares 10^12 samples.
        h5["trials/a"].create_dataset("position", shape=(10**12,), dtype="f8", chunks=(1024,))
    with pytest.raises(InputError, match="declares 1000000000000 samples"):
        read_log(path)


# ----------------------------------------------------------------------------------------- fuzzing


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(min_size=0, max_size=3000), suffix=st.sampled_from([".h5", ".csv", ".mat"]))
def test_random_bytes_give_only_project_errors(tmp_path, data, suffix):
    path = tmp_path / f"fuzz{suffix}"
    path.write_bytes(data)
    try:
        read_log(path)
    except TeleidError:
        pass


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    force=hnp.arrays(np.float64, st.integers(0, 300), elements=st.floats(allow_nan=True, allow_infinity=True, width=64)),
    position=hnp.arrays(np.float64, st.integers(0, 300), elements=st.floats(allow_nan=True, allow_infinity=True, width=64)),
    rate=st.floats(allow_nan=True, allow_infinity=True),
)
def test_random_arrays_give_only_project_errors(tmp_path, force, position, rate):
    path = tmp_path / "arr.h5"
    _write_raw_log(path, attrs={"sample_rate_hz": rate}, trials={"a": {"force": force, "position": position}})
    try:
        rec = read_log(path)
    except TeleidError:
        return
    t = rec.trials[0]
    assert np.isfinite(t.force).all() and np.isfinite(t.output).all() and t.force.size >= MIN_SAMPLES
    assert rec.sample_rate_hz > 0 and np.isfinite(rec.sample_rate_hz)


def test_mat_v5_huge_declared_size_refused_before_loading(tmp_path):
    """A v5 .mat whose array header declares 2e9 elements (patched into a small valid file):
    refused from the header, before scipy would allocate it."""
    import struct

    from scipy.io import savemat

    good = tmp_path / "good.mat"
    savemat(good, {"force": np.ones((1, 150)), "position": np.zeros((1, 150))})
    data = good.read_bytes()
    dims = struct.pack("<ii", 1, 150)
    assert data.count(dims) == 2
    bad = tmp_path / "huge.mat"
    bad.write_bytes(data.replace(dims, struct.pack("<ii", 1, 2_000_000_000), 1))
    with pytest.raises(InputError, match="declares 2000000000 elements"):
        read_log(bad, rate_hz=1000.0)
