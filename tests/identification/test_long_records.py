"""Long records: period detection that means "periodic", the ETFE's long-record
paths (no stacked copies, closed-form leakage terms, decimated transient estimate, thinned fit grid)
and the numpy peak finder. Records of 2-3 x 10^5 samples exercise the code paths of 30-minute logs
(the prefix detection is run with a short prefix, the decimated transient with a low threshold)."""

import numpy as np
import pytest
from scipy.signal import chirp

import sysid.identification.etfe as E
import sysid.identification.leakage as L
from sysid.identification.etfe import etfe, thin_response
from sysid.identification.full_fit import fit_full
from sysid.identification.leakage import remove_hermite, remove_line
from sysid.identification.peaks import find_peaks
from sysid.identification.periodic import detect_period
from sysid.simulated_rig import simulate_master
from sysid.teleoperation.internal_loop import master_zoh_response
from sysid.testbed import DEFAULT_TESTBED

FS = 5000.0


def log_sweep(duration_s, fs_hz, f0, f1, fade_s=0.01):
    """Log sweep f0 -> f1 with short cosine fades (the paper's excitation shape)."""
    t = np.arange(int(round(duration_s * fs_hz))) / fs_hz
    f = chirp(t, f0, duration_s, f1, method="logarithmic")
    m = int(fade_s * fs_hz)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(m) / m)
    f[:m] *= ramp
    f[-m:] *= ramp[::-1]
    return f


def multisine(period, rng):
    k = np.arange(1, period // 4, 3)
    phases = rng.uniform(0, 2 * np.pi, k.size)
    t = np.arange(period)
    one = np.sum(np.cos(2 * np.pi * np.outer(k, t) / period + phases[:, None]), axis=0)
    return one / np.max(np.abs(one))


# --------------------------------------------------------------------------- period detection


def test_slow_sweep_is_not_called_periodic():
    # 150 s at 2 kHz, 10 -> 5 Hz: successive cycles agree to 2 % of the peak for a while (a
    # detector without the coverage rule returns 11 "periods" of 267 samples, 1 % of the record); whole periods do
    # not cover most of the record, so it is not periodic.
    f = log_sweep(150.0, 2000.0, 10.0, 5.0)
    assert detect_period(f) == (0, 0, 0)
    assert detect_period(f, prefix=2**16) == (0, 0, 0)


def test_repeated_multisine_is_periodic_within_noise(rng):
    P, m = 5000, 60  # 300,000 samples
    one = multisine(P, rng)
    f = np.tile(one, m) + 0.002 * rng.standard_normal(P * m)  # noise 0.2 % of the peak, per sample
    # Both the whole-record search and the prefix candidate verified over the whole record.
    assert detect_period(f) == (P, 0, m)
    assert detect_period(f, prefix=4 * P + 123) == (P, 0, m)
    # With a lead-in of noise (idle samples before the excitation starts): still all periods.
    lead = 0.3 * rng.standard_normal(7 * P)
    g = np.concatenate([lead, np.tile(one, m)])
    P2, s2, m2 = detect_period(g, prefix=2**16)
    assert (P2, m2) == (P, m) and abs(s2 - lead.size) <= 2


def test_repetition_that_stops_after_the_prefix(rng):
    # Periodic over the prefix, a different signal after 40 % of the record: the candidate from
    # the prefix is checked over the whole record, where its run ends after 24 periods. A broadband
    # (multisine) section is still used as such (the Silverbox case); a single sinusoid is not.
    P = 5000
    tail = np.tile(multisine(P, rng), 36) * rng.permutation(P * 36) / (P * 36)
    f = np.concatenate([np.tile(multisine(P, rng), 24), tail])
    assert detect_period(f[: 24 * P]) == (P, 0, 24)
    assert detect_period(f, prefix=2**16) == (P, 0, 24)
    t = np.arange(24 * P)
    sine = np.sin(2 * np.pi * 7 * t / P)  # periodic with P too, but one harmonic of it
    g = np.concatenate([sine, tail])
    assert detect_period(g, prefix=2**16) == (0, 0, 0)
    # A broadband section shorter than MIN_PARTIAL_COVERAGE is not used.
    h = np.concatenate([np.tile(multisine(P, rng), 3), np.tile(tail, 3)])
    assert detect_period(h) == (0, 0, 0)


def test_periodic_etfe_uses_views_and_matches_the_analytic_response(rng):
    # 3 trials x 40 periods of a multisine (240,000 samples each) through the noise-free device:
    # every steady-state period is a record, the response is exact at the excited bins.
    tb = DEFAULT_TESTBED.ideal()
    P, m = 20000, 12
    force = np.tile(np.tile(multisine(P, rng), m), (3, 1))
    x = simulate_master(tb, force, FS)
    fr = etfe(force, x, FS, smooth=1)
    assert fr.leakage == "periodic" and fr.period_samples == P and fr.n_trials == 3 * (m - 1)
    G = master_zoh_response(tb.master_model(), fr.f_hz, FS)
    # Steady state after the first period: the slowest mode (3 Hz, zeta 0.35) decays by e^-26
    # per 4 s period, so the periods are exact up to rounding; 1e-6 is far above rounding and
    # far below any leakage (a non-periodic treatment of these records errs by percents).
    np.testing.assert_allclose(fr.raw_response, G, rtol=1e-6)
    # The records are views of the caller's arrays, not a stacked copy.
    rows = E._as_records(force, "force")
    assert all(np.shares_memory(r, force) for r in rows)


# ----------------------------------------------------------------------- non-periodic records


def test_closed_form_leakage_terms_equal_the_transforms_of_the_detrended_records(rng):
    n = 200_001
    x = np.cumsum(rng.standard_normal(n)) * 1e-6 + 0.3
    nb = (n - 1) // 2
    lo, hi = 5, 40_000
    line = L.line_removed_spectrum(x, nb, lo, hi)
    ref = np.fft.rfft(remove_line(x))[1 + lo : 1 + hi]
    scale = np.max(np.abs(ref))
    # Exact identities (constants and the ramp have closed-form DFTs): agreement to rounding of
    # a 2e5-point FFT, 1e-10 of the largest bin.
    np.testing.assert_allclose(line, ref, atol=1e-10 * scale, rtol=0)
    herm = line + L.hermite_minus_line_spectrum(x, FS, lo, hi)
    ref_h = np.fft.rfft(remove_hermite(x, FS)[0])[1 + lo : 1 + hi]
    np.testing.assert_allclose(herm, ref_h, atol=1e-10 * np.max(np.abs(ref_h)), rtol=0)


@pytest.fixture(scope="module")
def long_sweep_logs():
    """3 noisy trials of a 60 s log sweep 200 -> 0.1 Hz (300,000 samples each)."""
    F = np.tile(log_sweep(60.0, FS, 200.0, 0.1), (3, 1))
    return F, simulate_master(DEFAULT_TESTBED, F, FS, rng=np.random.default_rng(11))


def test_decimated_transient_estimate_matches_the_per_bin_one(long_sweep_logs, monkeypatch):
    F, x = long_sweep_logs
    decim = etfe(F, x, FS, smooth=1)  # 12,000 kept bins: centres 0.2 % apart above bin 500, interpolated
    monkeypatch.setattr(L, "LRM_ALL_BINS", 10**6)
    every = etfe(F, x, FS, smooth=1)  # every bin
    assert np.array_equal(every.f_hz, decim.f_hz)
    G = master_zoh_response(DEFAULT_TESTBED.master_model(), every.f_hz, FS)
    band = (every.f_hz >= 1) & (every.f_hz <= 150)
    err_every = np.abs(every.raw_response - G)[band] / np.abs(G[band])
    err_decim = np.abs(decim.raw_response - G)[band] / np.abs(G[band])
    # Measured: median errors 0.41 % for both, 95th percentiles 1.89 % (every bin) and 1.90 %
    # (decimated; the noise of this noisy testbed sets both). The interpolated transient may
    # add at most 0.05 % to the median error and 0.5 % to the 95th percentile.
    assert np.median(err_decim) <= np.median(err_every) + 5e-4
    assert np.quantile(err_decim, 0.95) <= np.quantile(err_every, 0.95) + 5e-3


def test_bins_below_the_sweep_are_dropped(long_sweep_logs):
    # Below 0.1 Hz the input is the sweep's last half-cycles acting as a pulse and the transient
    # cannot be separated: those bins are not reported.
    F, x = long_sweep_logs
    fr = etfe(F, x, FS)
    assert fr.f_hz[0] >= 0.1


def test_fit_on_the_thinned_long_sweep_finds_the_modes(long_sweep_logs):
    F, x = long_sweep_logs
    fr = etfe(F, x, FS)
    thin = thin_response(fr)
    assert fr.f_hz.size > 10_000 and thin.f_hz.size <= E.FIT_MAX_BINS
    assert np.all(np.diff(thin.f_hz) > 0)
    full = fit_full(thin)
    truth = DEFAULT_TESTBED.master_model().resonances_hz()
    # The identification target for data/paper-testbed.h5: both resonances within 1 % (measured:
    # 3.0010 and 71.993 Hz against 3.0006 and 71.992 Hz).
    np.testing.assert_allclose(full.resonances_hz, truth, rtol=0.01)
    assert full.supported


def test_thinning_leaves_short_records_alone(long_sweep_logs):
    F, x = long_sweep_logs
    short = etfe(F[:, :15000], x[:, :15000], FS)  # the paper's 3 s: 622 bins
    assert thin_response(short) is short


# ------------------------------------------------------------------------------- peak finder


def test_find_peaks_equals_scipy(rng):
    from scipy.signal import find_peaks as scipy_find_peaks

    for trial in range(400):
        n = int(rng.integers(3, 250))
        x = np.cumsum(rng.standard_normal(n)) if trial % 2 else np.round(rng.standard_normal(n), 1)  # plateaus
        prominence = float(rng.choice([0.0, 0.05, 0.1, 0.47, 1.0]))
        a, pa = scipy_find_peaks(x, prominence=prominence)
        b, pb = find_peaks(x, prominence=prominence)
        np.testing.assert_array_equal(b, a)
        np.testing.assert_allclose(pb["prominences"], pa["prominences"], rtol=1e-12)  # same arithmetic
