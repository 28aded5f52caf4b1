"""N-axis logs in every format: round trips, per-axis units and names, and the refusals, each one line."""

import h5py
import numpy as np
import pytest
import scipy.io

from sysid.errors import InputError, ParameterError
from sysid.io.axis_log import LogAxes
from sysid.io.logs import read_log, write_axis_log, write_csv_trial, write_log

FS = 5000.0
N = 400


@pytest.fixture()
def trial(rng):
    return rng.standard_normal((N, 3)), 1e-3 * rng.standard_normal((N, 3))


def test_hdf5_round_trip_keeps_every_axis_bit_for_bit(tmp_path, trial):
    f, x = trial
    write_log(tmp_path / "log.h5", {"t1": (f, x), "t2": (2 * f, 2 * x)}, sample_rate_hz=FS, attrs={"seed": 3})
    rec = read_log(tmp_path / "log.h5")
    assert (rec.n_axes, rec.n_trials, rec.axis_names) == (3, 2, ("x", "y", "z"))
    assert rec.axis_units == (("m", "N"),) * 3 and (rec.position_unit, rec.force_unit) == ("m", "N")
    np.testing.assert_array_equal(rec.trials[1].force, 2 * f)
    np.testing.assert_array_equal(rec.trials[0].output, x)
    with h5py.File(tmp_path / "log.h5") as h5:
        assert h5.attrs["n_axes"] == 3 and h5["trials/t1/force"].shape == (N, 3)
        assert h5.attrs["position_unit"] == "m"  # one string when the axes share it


def test_hdf5_per_axis_units_and_names(tmp_path, trial):
    f, x = trial
    axes = LogAxes.of(3, ["m", "m", "rad"], ["N", "N", "N m"], names=["x", "y", "roll"])
    write_axis_log(tmp_path / "log.h5", {"t": (f, x)}, axes, sample_rate_hz=FS, output_kind="velocity")
    rec = read_log(tmp_path / "log.h5")
    assert rec.axis_names == ("x", "y", "roll") and rec.output_kind == "velocity"
    assert rec.axis_units == (("m", "N"), ("m", "N"), ("rad", "N m"))
    assert (rec.position_unit, rec.force_unit) == ("m,m,rad", "N,N,N m")
    with h5py.File(tmp_path / "log.h5") as h5:
        assert list(h5["trials/t/velocity"].attrs["unit"]) == ["m/s", "m/s", "rad/s"]


def test_one_dimensional_arrays_stay_one_axis(tmp_path, trial):
    f, x = trial
    write_log(tmp_path / "one.h5", {"t": (f[:, 0], x[:, 0])}, sample_rate_hz=FS)
    rec = read_log(tmp_path / "one.h5")
    assert rec.n_axes == 1 and rec.axis_names == () and rec.trials[0].force.shape == (N,)
    with h5py.File(tmp_path / "one.h5") as h5:
        assert "n_axes" not in h5.attrs


def test_csv_axis_columns_with_units(tmp_path, trial):
    f, x = trial
    t = np.arange(N) / FS
    rows = "\n".join(",".join(repr(float(v)) for v in r) for r in np.column_stack([t, f, x]))
    header = "time (s),force_x [N],force_y [N],force_z [N m],position_x [m],position_y [m],position_z [rad]"
    (tmp_path / "a.csv").write_text(header + "\n" + rows + "\n")
    rec = read_log(tmp_path / "a.csv")
    assert rec.n_axes == 3 and rec.axis_names == ("x", "y", "z") and rec.sample_rate_hz == pytest.approx(FS)
    assert rec.axis_units == (("m", "N"), ("m", "N"), ("rad", "N m"))
    np.testing.assert_array_equal(rec.trials[0].force, f)
    np.testing.assert_array_equal(rec.trials[0].output, x)


def test_csv_written_and_named_columns(tmp_path, trial):
    f, x = trial
    write_csv_trial(tmp_path / "v.csv", np.arange(N) / FS, f, x, output_kind="velocity")
    rec = read_log(tmp_path / "v.csv")
    assert rec.output_kind == "velocity" and rec.n_axes == 3
    np.testing.assert_array_equal(rec.trials[0].output, x)
    two = read_log(tmp_path / "v.csv", input_name="force_z,force_x", output_name="velocity_z,velocity_x")
    assert two.axis_names == ("z", "x") and two.output_kind == "velocity"
    np.testing.assert_array_equal(two.trials[0].force, f[:, [2, 0]])


def test_mat_matrices_transposed_matrices_and_vectors(tmp_path, trial):
    f, x = trial
    t = np.arange(N) / FS
    scipy.io.savemat(tmp_path / "m.mat", {"force": f, "position": x, "t": t})
    scipy.io.savemat(tmp_path / "mt.mat", {"force": f.T, "position": x.T, "t": t})
    scipy.io.savemat(tmp_path / "v.mat", {"u1": f[:, 0], "u2": f[:, 1], "y1": x[:, 0], "y2": x[:, 1], "t": t})
    for name in ("m.mat", "mt.mat"):
        rec = read_log(tmp_path / name)
        assert rec.n_axes == 3
        np.testing.assert_array_equal(rec.trials[0].force, f)
    rec = read_log(tmp_path / "v.mat", input_name="u1,u2", output_name="y1,y2")
    assert rec.n_axes == 2 and rec.axis_names == ("x", "y")
    np.testing.assert_array_equal(rec.trials[0].output, x[:, :2])


BAD = {
    "n_axes disagrees": ({"n_axes": 2}, "does not match the force's 3"),
    "shapes differ": ({"position": np.ones((N, 2))}, "force has shape (400, 3) but position has (400, 2)"),
    "nan on an axis": ({"position": np.where(np.arange(3) == 2, np.nan, np.ones((N, 3)))}, "of axis 3 is nan"),
    "units for two axes": ({"position_unit": ["m", "m"]}, "position_unit names 2 units for 3 axes"),
    "unknown unit": ({"force_unit": ["N", "N", "lbf"]}, "force_unit"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_axis_logs_give_one_line_errors(tmp_path, case):
    change, fragment = BAD[case]
    attrs = {"schema": "teleid-log", "schema_version": 1, "sample_rate_hz": FS, "position_unit": "m",
             "force_unit": "N", "n_axes": 3}
    data = {"force": np.ones((N, 3)), "position": np.ones((N, 3))}
    for k, v in change.items():
        (data if k in data else attrs)[k] = v
    with h5py.File(tmp_path / "bad.h5", "w") as h5:
        h5.attrs.update(attrs)
        for k, v in data.items():
            h5.create_dataset(f"trials/a/{k}", data=v)
    with pytest.raises(InputError) as info:
        read_log(tmp_path / "bad.h5")
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_unit_option_may_not_contradict_a_column(tmp_path, trial):
    f, x = trial
    rows = "\n".join(",".join(repr(float(v)) for v in r) for r in np.column_stack([np.arange(N) / FS, f, x]))
    header = "time,force_x,force_y,force_z,position_x [rad],position_y,position_z"
    (tmp_path / "a.csv").write_text(header + "\n" + rows + "\n")
    with pytest.raises(InputError, match="declares position_unit 'rad', --position-unit says 'm'"):
        read_log(tmp_path / "a.csv", position_unit="m")


def test_files_with_other_axes_are_not_combined(tmp_path, trial):
    f, x = trial
    write_log(tmp_path / "a.h5", {"t": (f, x)}, sample_rate_hz=FS)
    write_log(tmp_path / "b.h5", {"t": (f[:, :2], x[:, :2])}, sample_rate_hz=FS)
    with pytest.raises(InputError, match="n_axes 2 differs from 3"):
        read_log([tmp_path / "a.h5", tmp_path / "b.h5"])


def test_writer_refuses_a_trial_with_other_axes(tmp_path, trial):
    f, x = trial
    with pytest.raises(ParameterError, match="trial b has 2 axes, the log 3"):
        write_log(tmp_path / "a.h5", {"a": (f, x), "b": (f[:, :2], x[:, :2])}, sample_rate_hz=FS)
