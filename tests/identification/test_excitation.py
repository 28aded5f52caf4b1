"""The excitation: designed sweep recovered from the signal, validation, file agreement."""

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.errors import ParameterError
from sysid.identification.excitation import SweepDesign, swept_sine
from sysid.io.excitation_file import read_excitation


def _crossings(x, fs):
    """Zero crossings of x [s], located by linear interpolation between samples."""
    i = np.nonzero(np.signbit(x[:-1]) != np.signbit(x[1:]))[0]
    return (i + x[i] / (x[i] - x[i + 1])) / fs


def _design_cycles(design, t):
    """Designed phase in cycles, the integral of the designed instantaneous frequency."""
    f0, f1, t1 = design.f_start_hz, design.f_stop_hz, design.duration_s
    if design.shape == "log":
        return f0 * t1 / np.log(f1 / f0) * ((f1 / f0) ** (t / t1) - 1)
    return f0 * t + (f1 - f0) * t**2 / (2 * t1)


@pytest.mark.parametrize("shape", ["log", "linear"])
def test_instantaneous_frequency_follows_design(shape):
    """The differentiated phase of the signal equals the designed instantaneous frequency.

    The signal's phase advances by half a cycle between consecutive zero crossings, so 0.5/dt is the
    measured frequency averaged over that half period; it is compared with the designed frequency
    averaged over the same interval (the exact integral of f(t)).
    """
    design = SweepDesign(shape=shape, fade_s=0.0)
    exc = swept_sine(design)
    tz = _crossings(exc.force_n, exc.sample_rate_hz)
    f_meas = 0.5 / np.diff(tz)
    f_design = np.diff(_design_cycles(design, tz)) / np.diff(tz)
    # Linear interpolation of a sine between samples misplaces a crossing by < 1e-4 of a period at
    # 200 Hz (25 samples per half period), so 0.2 % is ample; a wrong sweep law fails by far more.
    np.testing.assert_allclose(f_meas, f_design, rtol=2e-3)
    np.testing.assert_allclose(np.diff(_design_cycles(design, tz)), 0.5, rtol=2e-3)
    assert f_meas[0] == pytest.approx(200.0, rel=0.01)
    # The sweep reaches the low end: the last half period starts where half a cycle of phase remains
    # (log: (f - f1) t1 / ln(f0/f1) = 0.5 -> f = 1.37 Hz; linear: f = 8.2 Hz).
    assert f_meas[-1] < {"log": 2.0, "linear": 10.0}[shape]
    assert design.instantaneous_frequency_hz(3.0) == pytest.approx(0.1)


def test_log_sweep_spends_equal_time_per_decade():
    design = SweepDesign(fade_s=0.0)
    x = swept_sine(design).force_n
    fs = design.sample_rate_hz
    # Count zero crossings in the first and second decade below 200 Hz; a log sweep gives ten times
    # fewer cycles in the decade that is ten times lower.
    t_20 = 3.0 * np.log(200 / 20) / np.log(2000)
    t_2 = 3.0 * np.log(200 / 2) / np.log(2000)
    zc = np.nonzero(np.signbit(x[:-1]) != np.signbit(x[1:]))[0] / fs
    n1 = np.sum(zc < t_20)
    n2 = np.sum((zc >= t_20) & (zc < t_2))
    cycles_design_1 = 200 * (t_20) * (1 - 0.1) / np.log(10)  # integral of f over the first decade
    assert n1 / 2 == pytest.approx(cycles_design_1, rel=0.02)
    assert n1 / n2 == pytest.approx(10.0, rel=0.05)


def test_fade_and_tail():
    d = SweepDesign(fade_s=0.02, tail_s=0.5)
    x = swept_sine(d).force_n
    fs = d.sample_rate_hz
    assert x.size == round(3.5 * fs)
    assert np.all(x[round(3.0 * fs):] == 0.0)
    assert x[0] == 0.0
    assert np.max(np.abs(x)) <= d.amplitude_n
    # Inside the taper the envelope is below the amplitude, beyond it the sweep reaches it.
    assert np.max(np.abs(x[: round(0.002 * fs)])) < 0.05
    assert np.max(np.abs(x[round(0.02 * fs): round(0.1 * fs)])) > 0.99


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"f_start_hz": 3000.0}, "below Nyquist (2500 Hz"),
        ({"f_stop_hz": 2600.0}, "below Nyquist"),
        ({"f_start_hz": -1.0}, "f_start_hz = -1.0 must be positive"),
        ({"f_stop_hz": 0.0}, "f_stop_hz = 0.0 must be positive"),
        ({"duration_s": 0.01}, "at least 300 are needed"),
        ({"amplitude_n": 0.0}, "amplitude_n = 0.0"),
        ({"fade_s": 2.0}, "at most half the duration"),
        ({"tail_s": -1.0}, "tail_s = -1.0"),
        ({"shape": "cubic"}, "shape = 'cubic'"),
        ({"f_start_hz": 10.0, "f_stop_hz": 10.0}, "needs two frequencies"),
        ({"sample_rate_hz": float("nan")}, "sample_rate_hz = nan"),
    ],
)
def test_design_validation_names_value_and_limit(kwargs, fragment):
    with pytest.raises(ParameterError, match=None) as info:
        SweepDesign(**kwargs).validate()
    assert fragment in str(info.value)


def test_cli_csv_and_hdf5_agree(tmp_path):
    runner = CliRunner()
    h5 = tmp_path / "exc.h5"
    csv = tmp_path / "exc.csv"
    r = runner.invoke(cli, ["excite", "-o", str(h5), "--csv", str(csv), "--tail", "0.2"])
    assert r.exit_code == 0, r.output
    a = read_excitation(h5)
    b = read_excitation(csv)
    np.testing.assert_array_equal(a.force_n, b.force_n)  # CSV written with round-trip precision
    assert b.sample_rate_hz == pytest.approx(a.sample_rate_hz, rel=1e-12)
    assert a.attrs["f_start_hz"] == 200.0 and a.attrs["f_stop_hz"] == 0.1
    assert a.attrs["duration_s"] == 3.0 and a.attrs["tail_s"] == 0.2
    assert a.attrs["shape"] == "log" and a.attrs["amplitude_n"] == 1.0


def test_cli_refuses_bad_values_without_output(tmp_path):
    runner = CliRunner()
    out = tmp_path / "exc.h5"
    r = runner.invoke(cli, ["excite", "-o", str(out), "--f-start", "4000"])
    assert r.exit_code == 1
    assert "Error: f_start_hz = 4000 must be below Nyquist (2500 Hz" in r.output
    assert not out.exists()


def test_cli_plot(tmp_path):
    r = CliRunner().invoke(cli, ["excite", "-o", str(tmp_path / "e.h5"), "--plot", str(tmp_path / "e.png")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "e.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
