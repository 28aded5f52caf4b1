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
    assert r.exit_code == 2  # a value out of range: a usage error
    assert "Error: f_start_hz = 4000 must be below Nyquist (2500 Hz" in r.output
    assert not out.exists()


def test_cli_plot(tmp_path):
    r = CliRunner().invoke(cli, ["excite", "-o", str(tmp_path / "e.h5"), "--plot", str(tmp_path / "e.png")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "e.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------- random binary and multisine

from scipy.signal import welch  # noqa: E402

from sysid.identification.excitation import (  # noqa: E402
    BinaryDesign,
    MultisineDesign,
    multisine,
    random_binary,
)
from sysid.identification.periodic import detect_period  # noqa: E402


def _held_binary_psd(f, hold, fs, amplitude=1.0):
    """One-sided PSD [N^2/Hz] of +-A held for h samples: (2 A^2 / (h fs)) |D_h(w)|^2, with the
    Dirichlet kernel D_h = sin(w h/2) / sin(w/2), w = 2 pi f / fs (the sampled form of A^2 T sinc^2)."""
    w = 2 * np.pi * np.asarray(f) / fs
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where(w == 0, hold, np.sin(w * hold / 2) / np.sin(w / 2))
    return 2 * amplitude**2 / (hold * fs) * d**2


def test_default_hold_keeps_the_binary_spectrum_flat_over_the_band():
    """floor(fs / (8 f_hi)) puts f_hi at f h / fs <= 1/8, within 0.22 dB of the spectrum at DC."""
    for f_hi, fs in [(200.0, 5000.0), (1000.0, 5000.0), (300.0, 40000.0), (2000.0, 5000.0)]:
        d = BinaryDesign(f_hi_hz=f_hi, sample_rate_hz=fs).validate()
        ratio = _held_binary_psd(f_hi, d.hold_samples, fs) / _held_binary_psd(0.0, d.hold_samples, fs)
        assert 10 * np.log10(ratio) > -0.23, (f_hi, fs, d.hold_samples)
        assert d.hold_samples == max(1, int(fs / (8 * f_hi)))


def test_binary_spectrum_is_the_held_random_sequence():
    """Welch's estimate over 40 s at 5 kHz (97 overlapping Hann segments of 4096: 1-sigma scatter
    ~11 % per bin; averaged over 64 neighbouring bins, ~32 independent ones, ~2 %) follows the
    analytic PSD of the held sequence within 10 % (5 sigma), from 2 Hz to 0.9 of the first null at fs/h."""
    d = BinaryDesign(f_hi_hz=200.0, duration_s=40.0, amplitude_n=2.0, seed=5)
    exc = random_binary(d)
    fs, hold = exc.sample_rate_hz, exc.design.hold_samples
    assert hold == 3 and set(np.unique(exc.force_n)) == {-2.0, 2.0}
    blocks = exc.force_n[: exc.force_n.size // hold * hold].reshape(-1, hold)
    assert np.all(blocks == blocks[:, :1])  # the sign changes only at block boundaries
    f, p = welch(exc.force_n, fs=fs, nperseg=4096)
    band = (f >= 2.0) & (f <= 0.9 * fs / hold)
    ratio = p[band] / _held_binary_psd(f[band], hold, fs, 2.0)
    smooth = np.convolve(ratio, np.ones(64) / 64, mode="valid")
    np.testing.assert_allclose(smooth, 1.0, atol=0.1)


def test_binary_is_deterministic_for_its_seed_and_refuses_a_hold_that_misses_the_band():
    a, b, c = (random_binary(BinaryDesign(seed=s)).force_n for s in (4, 4, 5))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    with pytest.raises(ParameterError) as info:
        BinaryDesign(hold_samples=20).validate()
    assert str(info.value) == ("hold_samples = 20 at 5000 Hz puts the spectrum's -3 dB point at 110.8 Hz, "
                               "below f_hi_hz = 200 (hold at most 11 samples)")
    with pytest.raises(ParameterError, match=r"f_hi_hz = 2400 is above 2215 Hz, where a random binary signal"):
        BinaryDesign(f_hi_hz=2400.0).validate()
    x = random_binary(BinaryDesign(tail_s=0.5)).force_n
    assert x.size == 17500 and np.all(x[15000:] == 0.0)


@pytest.mark.parametrize("phases", ["random", "schroeder"])
def test_multisine_excites_exactly_the_designed_bins_in_whole_periods(phases):
    d = MultisineDesign(f_lo_hz=3.0, f_hi_hz=480.0, duration_s=2.0, sample_rate_hz=5000.0, amplitude_n=1.5,
                        periods=4, phases=phases, seed=2)
    exc = multisine(d)
    x, P = exc.force_n, exc.attrs["period_samples"]
    assert P == 2500 and x.size == 4 * P and exc.attrs["bin_spacing_hz"] == 2.0
    assert (exc.attrs["first_bin"], exc.attrs["last_bin"]) == (2, 240)  # 4 Hz (3 Hz is no harmonic) to 480 Hz
    np.testing.assert_array_equal(x[P:], x[:-P])
    assert np.max(np.abs(x)) == pytest.approx(1.5, rel=1e-15)
    X = np.fft.rfft(x[:P])
    bins = np.arange(2, 241)
    off = np.delete(np.abs(X), bins)
    assert np.max(off) < 1e-12 * np.max(np.abs(X))  # round-off only: nothing leaks off the bins
    np.testing.assert_allclose(np.abs(X[bins]), np.abs(X[bins[0]]), rtol=1e-12)  # a flat amplitude spectrum
    if phases == "schroeder":
        k = np.arange(1, bins.size + 1)
        expected = -np.pi * k * (k - 1) / bins.size
        np.testing.assert_allclose(np.angle(X[bins] * np.exp(-1j * expected)), 0.0, atol=1e-9)
    assert detect_period(x) == (P, 0, 4)  # teleid's ETFE recognises the periods


def test_schroeder_phases_lower_the_crest_factor():
    """Schroeder's phases keep the crest factor (peak / rms) near sqrt(2) x 1.1-1.2 for many bins;
    random phases give ~3 (the peak of a near-Gaussian signal over thousands of samples)."""
    crest = {}
    for phases in ("random", "schroeder"):
        x = multisine(MultisineDesign(f_lo_hz=1.0, f_hi_hz=500.0, duration_s=4.0, phases=phases)).force_n
        crest[phases] = np.max(np.abs(x)) / np.sqrt(np.mean(x**2))
    assert crest["schroeder"] < 2.0 < crest["random"]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"periods": 2}, "periods = 2 must be a whole number, at least 3 (the ETFE drops the first as the "
                         "transient and averages the others)"),
        ({"periods": 7}, "duration_s = 3 at 5000 Hz is 15000 samples, not a whole number of 7 periods (e.g. 2.9988 s)"),
        ({"f_lo_hz": 300.5, "f_hi_hz": 301.0}, "no harmonic of 1/period = 1.33333 Hz lies in [300.5, 301] Hz; "
                                               "lengthen the period or widen the band"),
        ({"phases": "chirp"}, "phases = 'chirp' is not one of random, schroeder"),
        ({"f_hi_hz": 2500.0}, "f_hi_hz = 2500 must be below Nyquist (2500 Hz at 5000 Hz)"),
        ({"f_lo_hz": 300.0}, "f_lo_hz = 300 must be below f_hi_hz = 200"),
        ({"seed": -1}, "seed = -1 must be a whole number >= 0"),
    ],
)
def test_multisine_validation(kwargs, message):
    with pytest.raises(ParameterError) as info:
        MultisineDesign(**kwargs).validate()
    assert str(info.value) == message


def test_cli_binary_and_multisine_record_every_design_parameter(tmp_path):
    runner = CliRunner()
    r = runner.invoke(cli, ["excite", "-o", str(tmp_path / "b.h5"), "--shape", "binary", "--f-start", "300",
                            "--f-stop", "2", "--duration", "2", "--seed", "7", "--tail", "0.5"])
    assert r.exit_code == 0, r.output
    a = read_excitation(tmp_path / "b.h5").attrs
    assert {k: a[k] for k in ("shape", "f_lo_hz", "f_hi_hz", "duration_s", "amplitude_n", "hold_samples", "seed",
                              "tail_s")} == {"shape": "binary", "f_lo_hz": 2.0, "f_hi_hz": 300.0, "duration_s": 2.0,
                                             "amplitude_n": 1.0, "hold_samples": 2, "seed": 7, "tail_s": 0.5}
    np.testing.assert_array_equal(read_excitation(tmp_path / "b.h5").force_n, random_binary(BinaryDesign(
        f_lo_hz=2.0, f_hi_hz=300.0, duration_s=2.0, seed=7, tail_s=0.5)).force_n)
    r = runner.invoke(cli, ["excite", "-o", str(tmp_path / "m.h5"), "--shape", "multisine", "--f-start", "1",
                            "--f-stop", "400", "--duration", "4", "--periods", "4", "--phases", "schroeder"])
    assert r.exit_code == 0, r.output
    assert "Schroeder-phase multisine on 400 bins 1-400 Hz (every 1 Hz), 4 periods of 1 s" in r.stdout
    a = read_excitation(tmp_path / "m.h5").attrs
    assert {k: a[k] for k in ("shape", "f_lo_hz", "f_hi_hz", "periods", "phases", "period_samples", "first_bin",
                              "last_bin", "bin_spacing_hz")} == {
        "shape": "multisine", "f_lo_hz": 1.0, "f_hi_hz": 400.0, "periods": 4, "phases": "schroeder",
        "period_samples": 5000, "first_bin": 1, "last_bin": 400, "bin_spacing_hz": 1.0}


def test_cli_force_limit_warns_before_writing(tmp_path):
    runner = CliRunner()
    r = runner.invoke(cli, ["excite", "-o", str(tmp_path / "e.h5"), "--shape", "binary", "--amplitude", "3",
                            "--force-limit", "2.5"])
    assert r.exit_code == 0, r.output
    assert r.stderr == ("warning: the excitation's peak 3 N exceeds --force-limit 2.5 N; "
                        "a drive with that limit will clip it\n")
    assert (tmp_path / "e.h5").exists()
    r = runner.invoke(cli, ["excite", "-o", str(tmp_path / "f.h5"), "--force-limit", "2.5"])
    assert r.exit_code == 0 and r.stderr == ""


def test_cli_refuses_an_option_of_another_shape(tmp_path):
    r = CliRunner().invoke(cli, ["excite", "-o", str(tmp_path / "e.h5"), "--shape", "multisine", "--hold", "3"])
    assert r.exit_code == 2 and "--hold applies to --shape binary, not multisine" in r.output
    r = CliRunner().invoke(cli, ["excite", "-o", str(tmp_path / "e.h5"), "--fade", "0.1", "--shape", "binary"])
    assert r.exit_code == 2 and "--fade applies to --shape log or linear, not binary" in r.output
    assert not (tmp_path / "e.h5").exists()


def test_examples_in_the_excitation_docstring_run():
    import doctest

    import sysid.identification.excitation as module

    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0
