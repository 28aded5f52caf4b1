"""ETFE (sysid.identification.etfe): against the analytic ZOH response of the simulated master, and its options."""

import numpy as np
import pytest
from scipy.signal import chirp

from sysid.errors import InputError, ParameterError
from sysid.identification.etfe import boxcar, etfe
from sysid.models import FullModel
from sysid.simulated_rig import simulate_master
from sysid.teleoperation.internal_loop import master_zoh_response
from sysid.testbed import DEFAULT_TESTBED

FS = 5000.0


def paper_sweep(duration_s=3.0, fs_hz=FS, f0=200.0, f1=0.1, amp=1.0, fade_s=0.01):
    """The paper's excitation: log sweep 200 -> 0.1 Hz, 1 N, short cosine fades, no tail."""
    n = int(round(duration_s * fs_hz))
    t = np.arange(n) / fs_hz
    f = amp * chirp(t, f0, duration_s, f1, method="logarithmic")
    m = int(fade_s * fs_hz)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
    f[:m] *= ramp
    f[-m:] *= ramp[::-1]
    return f


@pytest.fixture(scope="module")
def ideal_logs():
    tb = DEFAULT_TESTBED.ideal()
    F = np.tile(paper_sweep(), (3, 1))
    return tb, F, simulate_master(tb, F, FS)


@pytest.fixture(scope="module")
def noisy_logs():
    tb = DEFAULT_TESTBED
    F = np.tile(paper_sweep(), (3, 1))
    return tb, F, simulate_master(tb, F, FS, rng=np.random.default_rng(7))


def _band(fr, lo, hi):
    return (fr.f_hz >= lo) & (fr.f_hz <= hi)


def test_transient_removal_recovers_the_sampled_response(ideal_logs):
    tb, F, x = ideal_logs
    fr = etfe(F, x, FS, smooth=1)
    G = master_zoh_response(tb.master_model(), fr.f_hz, FS)
    # Noise-free: what is left is the part of the record's transient that neither the local
    # rational model nor the end-slope cubic removes. Measured: <= 1.3 % from 1 Hz to 150 Hz
    # (largest at the 1 Hz edge and next to the modes).
    sel = _band(fr, 1.0, 150.0)
    np.testing.assert_allclose(fr.raw_response[sel], G[sel], rtol=0.02)
    # The paper's bare ratio on the same record is off by far more than that above 10 Hz.
    plain = etfe(F, x, FS, smooth=1, leakage="none")
    err = np.abs(plain.raw_response / G - 1)
    assert np.median(err[_band(fr, 10.0, 150.0)]) > 1.0
    # Removing the end-point line alone is not enough either (15-35 % near 10-30 Hz).
    line = etfe(F, x, FS, smooth=1, leakage="line")
    assert np.max(np.abs(line.raw_response / G - 1)[_band(fr, 5.0, 50.0)]) > 0.1


def test_smoothed_estimate_follows_the_response_away_from_sharp_features(ideal_logs):
    tb, F, x = ideal_logs
    fr = etfe(F, x, FS, smooth=5)
    G = master_zoh_response(tb.master_model(), fr.f_hz, FS)
    # A 5-bin (1.67 Hz) boxcar of magnitude and phase is exact only where the response is close to
    # linear over the window: 10-30 Hz (away from the 3 Hz mode and the 37 Hz antiresonance)
    # within 2 %, measured 1.1 %.
    sel = _band(fr, 10.0, 30.0)
    np.testing.assert_allclose(fr.response[sel], G[sel], rtol=0.02)
    # Log smoothing with a 2 % window keeps the 3 Hz mode (measured 0.3 % at 2-5 Hz).
    frl = etfe(F, x, FS, smooth=2, log_smooth=True)
    sel = _band(frl, 2.0, 5.0)
    np.testing.assert_allclose(frl.response[sel], G[sel], rtol=0.01)


def test_uncertainty_is_calibrated_on_noisy_trials(noisy_logs):
    tb, F, x = noisy_logs
    fr = etfe(F, x, FS)
    G = master_zoh_response(tb.master_model(), fr.f_hz, FS)
    sel = _band(fr, 5.0, 60.0)
    z = np.abs(fr.raw_response - G)[sel] / fr.uncertainty[sel]
    # For a complex Gaussian error with E|e|^2 = sigma^2 the median of |e|/sigma is sqrt(ln 2) =
    # 0.83 (measured 0.74-0.94 over seeds); an estimate off by a factor 2 either way fails.
    assert 0.45 < np.median(z) < 1.6
    assert np.all((fr.coherence[sel] > 0.9) & (fr.coherence[sel] <= 1.0))


def test_h1_equals_the_ratio_for_identical_noise_free_trials(ideal_logs):
    tb, F, x = ideal_logs
    a = etfe(F, x, FS, smooth=1)
    b = etfe(F, x, FS, smooth=1, estimator="h1")
    # sum X F* / sum |F|^2 over identical records is X/F: equal up to the rounding of the
    # transient solves (measured 3e-9).
    np.testing.assert_allclose(b.raw_response, a.raw_response, rtol=1e-7)


@pytest.mark.parametrize("kind,order", [("velocity", 1), ("acceleration", 2)])
def test_velocity_and_acceleration_are_converted_to_position(rng, kind, order):
    # Band-limited periodic signals with an analytic response: x = Re(G F), v = x', a = x''.
    fs, period, n_periods = 1000.0, 1000, 4
    model = FullModel(0.2, 0.3, 4000.0, 3.0, 300.0, 15.0)
    k = np.arange(3, 200, 7)
    f_k = k * fs / period
    t = np.arange(period * n_periods) / fs
    ph = rng.uniform(0, 2 * np.pi, k.size)
    G = model.response(f_k)
    w = 2 * np.pi * f_k
    force = np.sum(np.cos(np.outer(t, w) + ph), axis=1)
    out = np.sum((np.abs(G) * (1j * w) ** order * np.exp(1j * (np.outer(t, w) + ph + np.angle(G)))).real, axis=1)
    fr = etfe(force, out, fs, smooth=1, output_kind=kind, periodic=period, intersample="bl")
    np.testing.assert_allclose(fr.f_hz, f_k)
    # Exact for whole periods of band-limited signals, to rounding.
    np.testing.assert_allclose(fr.raw_response, G, rtol=1e-8)


def test_boxcar():
    np.testing.assert_allclose(boxcar(np.arange(5.0), 1), [0.5, 1, 2, 3, 3.5])


def test_bad_inputs_raise_clear_errors(ideal_logs):
    tb, F, x = ideal_logs
    with pytest.raises(InputError, match="constant"):
        etfe(np.zeros_like(F), x, FS)
    with pytest.raises(InputError, match="shape"):
        etfe(F, x[:, :-5], FS)
    with pytest.raises(ParameterError, match="estimator"):
        etfe(F, x, FS, estimator="welch")
    with pytest.raises(ParameterError, match="smooth"):
        etfe(F, x, FS, smooth=0)
    with pytest.raises(InputError, match="record"):
        etfe(F[:1], x[:1], FS, min_records=2)


# ------------------------------------------------------------------------ errors name the file


def test_recording_errors_name_the_file_and_trial(rng):
    from sysid.identification.etfe import etfe_from_recording
    from sysid.io.recording import Recording, Trial

    F = paper_sweep()
    x = 1e-4 * rng.standard_normal(F.size)
    good = Trial("t0", F, x, source="a.h5")
    flat = Trial("t1", np.zeros_like(F), x, source="b.h5")
    # A constant force in one trial: that file and that trial are named.
    with pytest.raises(InputError, match=r"b\.h5: trial t1: the force is constant"):
        etfe_from_recording(Recording(trials=(good, flat), sample_rate_hz=FS, sources=("a.h5", "b.h5")))
    # Unequal lengths: each trial's file and length.
    short = Trial("t2", F[:-10], x[:-10], source="c.h5")
    with pytest.raises(InputError, match=r"c\.h5: t2 14990"):
        etfe_from_recording(Recording(trials=(good, short), sample_rate_hz=FS, sources=("a.h5", "c.h5")))
    # An error raised inside the estimator (too few records here) names the recording's files.
    with pytest.raises(InputError, match=r"^a\.h5: 1 record\(s\) to average, at least 2"):
        etfe_from_recording(Recording(trials=(good,), sample_rate_hz=FS, sources=("a.h5",)), min_records=2)


def _linear_chirp_etfe(testbed, f_stop_hz):
    fs = 5000.0
    t = np.arange(int(4 * fs)) / fs
    F = np.tile(chirp(t, 0.5, 4.0, f_stop_hz, method="linear"), (2, 1))
    fr = etfe(F, simulate_master(testbed.ideal(), F, fs), fs, smooth=1)
    G = master_zoh_response(testbed.ideal().master_model(), fr.f_hz, fs)
    below = fr.f_hz < 0.8 * f_stop_hz
    return fr, np.abs(fr.raw_response - G)[below] / np.abs(G[below])


def test_an_up_chirps_low_bins_are_kept_where_its_transient_is_small():
    # A linear chirp 0.5-1000 Hz in 4 s passes its low frequencies too fast for the local model to
    # separate response from transient below 88 Hz; on the realistic testbed the record ends with
    # small, fast motion (end-slope term below 1e-3 of the response from 57 Hz), so those bins are
    # kept. Measured on the noise-free record: 0.44 % largest error against the exact response
    # (4e-6 where the local model separates); the target is 0.5 %.
    from sysid.testbed import bundled_testbed

    fr, err = _linear_chirp_etfe(bundled_testbed("realistic"), 1000.0)
    assert fr.f_hz[0] < 60.0
    assert np.max(err) <= 5e-3


def test_an_up_chirps_low_bins_are_dropped_where_its_transient_is_not():
    # On the default testbed the hand's 3 Hz mode still rings at the record's end: its end-slope
    # term is 2-9 % of the response below 44 Hz, where the local model cannot separate it (keeping
    # those bins left errors of 2-4 %), so they are dropped, and the reason says why.
    fr, err = _linear_chirp_etfe(DEFAULT_TESTBED, 500.0)
    assert fr.f_hz[0] >= 40.0
    assert np.max(err) <= 1e-4
    assert "transient cannot be told" in fr.start_reason


def test_a_model_is_smoothed_as_the_etfe_was_up_to_the_bands_edges(ideal_logs):
    # The ETFE's smoothing window at a band's first bin holds bins below the band; a model smoothed
    # over the band's bins alone would shrink its window there and read the response's slope as an
    # error (the sign check flagged right models at a band's edge on the antiresonance's flank).
    # The model that is the raw estimate itself, smoothed as the ETFE was, is the ETFE exactly.
    from sysid.identification.etfe import smoothed_like, smoothed_model

    tb, F, x = ideal_logs
    fr = etfe(F, x, FS, smooth=5)
    band = _band(fr, 30.0, 60.0)  # from the antiresonance's steep flank
    f = fr.f_hz[band]

    def raw(f_hz):
        return fr.raw_response[np.searchsorted(fr.f_hz, f_hz)]

    np.testing.assert_allclose(smoothed_model(fr, f, raw), fr.response[band], rtol=1e-12)
    shrunk = smoothed_like(fr, f, raw(f))
    assert abs(shrunk[0] / fr.response[band][0] - 1) > 0.01  # what the shrunk window does there (measured 5.7 %)
