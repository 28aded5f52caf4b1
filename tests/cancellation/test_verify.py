"""`teleid verify`: model- and data-based attenuation (Eq. 6, Fig. 11), warnings, stability, CLI."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.attenuation import attenuation
from sysid.cancellation.filter_design import discretize_reduced
from sysid.cancellation.verify import (
    VerifyOptions,
    cancelled_positions,
    sign_change,
    verify,
)
from sysid.errors import InputError, ParameterError
from sysid.identification.excitation import SweepDesign, swept_sine
from sysid.io.logs import read_log, write_log
from sysid.io.model_file import load_model, model_dict, model_from_dict
from sysid.io.recording import Recording, Trial
from sysid.models import ReducedModel
from sysid.simulated_rig import simulate_master
from sysid.teleoperation.internal_loop import (
    Compensation,
    default_grid,
    lambda_max,
    master_zoh_response,
)
from sysid.testbed import DEFAULT_TESTBED
from tests.conftest import DATA, chain_of

FIXTURE = DATA / "paper-testbed.h5"
TESTBED_JSON = DATA / "testbed.json"
FS = 5000.0
TRUTH = DEFAULT_TESTBED.master_model()
F_MODE = TRUTH.resonances_hz()[-1]  # ~72 Hz (testbed docstring)


def reduced(mass=None, zeta=0.05) -> ReducedModel:
    """The brief's truth-based cancellation model: the motor mass on a spring tuned to the mode."""
    m = TRUTH.motor_mass if mass is None else mass
    k = m * (2 * np.pi * F_MODE) ** 2
    return ReducedModel(mass=m, damping=2 * zeta * np.sqrt(k * m), stiffness=k)


def model_file(red=None, full=TRUTH, **kw):
    return model_from_dict(model_dict(full, red or reduced(), sample_rate_hz=FS, **kw), source="MODEL.json")


def write_model(path: Path, red=None, **kw) -> Path:
    kw.setdefault("reduced_verdict", "good")
    path.write_text(json.dumps(model_dict(TRUTH, red or reduced(), sample_rate_hz=FS, **kw)))
    return path


@pytest.fixture(scope="module")
def ideal_log() -> Recording:
    """One noise-free trial of the paper's protocol on the ideal (linear, unquantised) testbed."""
    force = swept_sine(SweepDesign()).force_n
    x = simulate_master(DEFAULT_TESTBED.ideal(), force, FS)
    return Recording(trials=(Trial("a", force, x),), sample_rate_hz=FS)


@pytest.fixture(scope="module")
def short_log(tmp_path_factory, fixture_log) -> Path:
    """The fixture's first trial alone (the CLI tests check plumbing, not statistics: 3x faster)."""
    path = tmp_path_factory.mktemp("logs") / "one-trial.h5"
    t = fixture_log.trials[0]
    write_log(path, {t.name: (t.force, t.output)}, sample_rate_hz=FS)
    return path


@pytest.fixture(scope="module")
def fixture_log() -> Recording:
    return read_log(FIXTURE)


# ------------------------------------------------------------------------------------ the pieces


def test_attenuation_and_sign_change_on_hand_made_numbers():
    raw = np.array([1.0, 1.0, 1.0 + 0j, 2.0])
    canc = np.array([0.5, -0.25, 1j, 0.0])
    np.testing.assert_array_equal(attenuation(raw, canc), [2.0, 4.0, 1.0, np.inf])
    # Eq. 6 changes sign when Re(canc/raw) < 0: only the second entry.
    np.testing.assert_array_equal(sign_change(raw, canc), [False, True, False, False])


def test_cancelled_positions_subtract_the_exported_filter(rng):
    tf = discretize_reduced(reduced(), FS)
    force = rng.standard_normal((2, 500))
    x = rng.standard_normal((2, 500))
    from scipy.signal import lfilter

    np.testing.assert_array_equal(cancelled_positions(force, x, tf), x - lfilter(tf.b, tf.a, force, axis=-1))


# ------------------------------------------------------------------------------- physics checks


def test_model_attenuation_is_eq6_over_eq1_in_the_sampled_domain(ideal_log):
    res = verify(model_file(), ideal_log)
    f = res.f_hz
    Gf = master_zoh_response(TRUTH, f, FS)
    Gh = discretize_reduced(reduced(), FS).response(f)
    # The same formula evaluated independently (matrix exponential here, partial fractions in
    # verify): equal to rounding, 1e-10 after the subtraction of two nearly equal responses.
    np.testing.assert_allclose(res.attenuation_model, np.abs(Gf) / np.abs(Gf - Gh), rtol=1e-10)


def test_data_attenuation_equals_model_attenuation_on_noise_free_data(ideal_log):
    # On an exact linear simulation (exact ZOH, no noise) the only difference is the estimator's own:
    # Welch's Hann segments weight the response to a sweep, which rings on after the sweep has
    # passed a frequency, by the window's slope there. Measured on this one-trial log (1.17 s
    # segments, 0.86 Hz): the raw H1 within 14 % of Gf_zoh per estimate over 20-100 Hz, the
    # cancelled within 34 % (next to the mode, where |Gf - Ghat| rings longest), the attenuation
    # per estimate within 16 %, its median estimate within 0.8 %; the band's median within 0.7 %
    # and the median at the mode within 7 %.
    res = verify(model_file(), ideal_log, VerifyOptions(band_hz=(20.0, 100.0)))
    sel = (res.f_hz >= 20) & (res.f_hz <= 100)
    error = np.abs(res.attenuation_data[sel] / res.attenuation_model[sel] - 1)
    assert np.median(error) <= 0.01 and np.max(error) <= 0.2, (np.median(error), np.max(error))
    np.testing.assert_allclose(res.data_median, res.model_median, rtol=0.01)
    np.testing.assert_allclose(res.data_at_mode, res.model_at_mode, rtol=0.1)
    # ... and the cancelled estimate is Gf_zoh - Ghat itself, phase included, not just its magnitude
    # (the median complex error measured: 1.8 %).
    assert np.median(np.abs(res.etfe_cancelled[sel] / res.model_cancelled[sel] - 1)) <= 0.03


def test_model_side_follows_the_fits_delay_and_intersample(ideal_log):
    # A fitted latency tau multiplies Gf by e^{-j w tau}; "bl" uses the continuous response.
    d = model_dict(TRUTH, reduced(), sample_rate_hz=FS)
    d["full"]["delay_s"] = 2e-4
    d["etfe"] = {"intersample": "bl"}
    mf = model_from_dict(d)
    f = np.array([50.0, 72.0, 100.0])
    tf = discretize_reduced(reduced(), FS)
    from sysid.cancellation.verify import model_responses

    Gf, Gc = model_responses(mf, tf, f)
    np.testing.assert_allclose(Gf, TRUTH.response(f) * np.exp(-2j * np.pi * f * 2e-4), rtol=1e-12)
    np.testing.assert_allclose(Gc, Gf - tf.response(f), rtol=1e-12)
    d["etfe"] = {"intersample": "foh"}
    with pytest.raises(InputError, match="etfe.intersample = 'foh'"):
        model_from_dict(d)


def test_perfect_cancellation_model_would_give_unbounded_attenuation():
    # If the "device" were the reduced model itself, Gf - Ghat is only Tustin-vs-ZOH mismatch:
    # the attenuation grows as frequency falls (both discretisations agree to O((wT)^2)).
    from sysid.sampled import filter_response

    red = reduced()
    tf = discretize_reduced(red, FS)
    f = np.array([5.0, 50.0])
    from sysid.sampled import ss_zoh_response

    A = np.array([[0, 1], [-red.stiffness / red.mass, -red.damping / red.mass]])
    B = np.array([[0], [1 / red.mass]])
    H = ss_zoh_response(A, B, [[1, 0]], [[0]], f, FS)[:, 0, 0]
    att = attenuation(H, H - filter_response(tf.b, tf.a, f, FS))
    assert att[0] > att[1] > 10


# ---------------------------------------------------------------- the attenuation target (fixture)


def test_fixture_attenuation_at_the_structural_mode_meets_the_paper(fixture_log):
    """Target: data-based >= 3 at the structural mode (the paper's factor), model-based within 30 %
    there and within 20 % over the band.

    Made with the truth-based cancellation model (motor mass, resonance at the structural mode,
    zeta = 0.05); test_fitted_model_on_fixture checks the fitted one. Measured: data 3.63 and model
    4.63 at the mode, 3.24 and 3.38 over the band. At the mode the Welch estimate (0.55 Hz, 1.86 s
    Hann segments) is low because the sweep passes 72 Hz 0.4 s into the first segment, on the
    window's rising flank, and the cancelled response rings on under it (at 1 Hz resolution, on the
    window's crest: 4.74 and 4.70).
    """
    res = verify(model_file(), fixture_log)
    assert res.data_at_mode >= 3.0, res.data_at_mode
    assert abs(res.model_at_mode / res.data_at_mode - 1) <= 0.30
    assert abs(res.model_median / res.data_median - 1) <= 0.20
    assert res.structural_hz == pytest.approx(F_MODE)


def test_fitted_model_on_fixture(tmp_path, fixture_log):
    """The same target with the model `teleid fit` makes from the fixture, through MODEL.json.

    Measured (2026-12-13): data 5.06 and model 5.05 at the mode; predicted lambda_max 5.5 -> 21.
    """
    model = tmp_path / "model.json"
    res = CliRunner().invoke(cli, ["fit", str(FIXTURE), "-o", str(model)])
    assert res.exit_code == 0, res.output
    out = verify(load_model(model), fixture_log, VerifyOptions(testbed=DEFAULT_TESTBED))
    assert out.data_at_mode >= 3.0, out.data_at_mode
    assert abs(out.model_at_mode / out.data_at_mode - 1) <= 0.20
    assert abs(out.model_median / out.data_median - 1) <= 0.20
    # The paper's claim that the attenuation at crossover carries over to the loop (Sec. 6: the
    # stable force-feedback gain triples).
    assert out.stability.ratio >= 3.0, out.stability


def test_fitted_model_on_the_backlash_fixture(tmp_path):
    """Paper Sec. 7: with transmission backlash the cancellation still helps (measured: data 5.2,
    model 4.0 at the mode). The linear full model describes this device less well, so only the
    data-based figure is held to the paper's factor of three here."""
    log = FIXTURE.with_name("backlash.h5")
    model = tmp_path / "model.json"
    res = CliRunner().invoke(cli, ["fit", str(log), "-o", str(model)])
    assert res.exit_code == 0, res.output
    out = verify(load_model(model), read_log(log))
    assert out.data_at_mode >= 3.0 and out.data_median >= 3.0, (out.data_at_mode, out.data_median)


# ------------------------------------------------------------------------------------- warnings


def test_warns_where_the_model_over_estimates_and_amplifies(ideal_log):
    # Half the motor mass: Ghat ~ 2 Gf at high frequency, so Gf - Ghat ~ -Gf: Eq. 6 changes sign.
    res = verify(model_file(reduced(mass=0.5 * TRUTH.motor_mass)), ideal_log, VerifyOptions(band_hz=(100.0, 150.0)))
    text = " | ".join(res.warnings)
    assert "model: the cancellation over-estimates" in text and "data: the cancellation over-estimates" in text
    assert "Eq. 6 changes sign" in text
    # |Gf - Ghat| ~ |Gf| there: attenuation about 1, not a useful cancellation.
    assert res.model_median < 1.5


def test_no_warnings_where_the_cancellation_works(ideal_log):
    modal = reduced(mass=TRUTH.motor_mass * (TRUTH.motor_mass + TRUTH.handle_mass) / TRUTH.handle_mass)
    res = verify(model_file(modal), ideal_log, VerifyOptions(band_hz=(68.0, 110.0)))
    assert res.warnings == ()
    assert res.model_min > 1 and res.data_min > 1


def test_amplification_warning_near_the_antiresonance(ideal_log):
    # Gf has a zero near 38 Hz (testbed docstring): any non-zero Ghat amplifies there.
    res = verify(model_file(), ideal_log, VerifyOptions(band_hz=(30.0, 45.0)))
    assert any("amplifies the loop" in w and "Hz" in w for w in res.warnings)
    assert res.model_min < 1 and res.data_min < 1


# ----------------------------------------------------------------------------------------- bands


def test_default_band_is_where_the_logs_are_coherent_in_the_fit_band_or_up_to_the_loops_crossover(ideal_log):
    """Without a loop the default band is the fit band (the reduced model's band_hz, else [2/3, 3/2] x
    the mode); with one, from the lowest frequency with data up to the loop's crossover; either way
    only its bins where the logs' coherence is at least 0.5 count."""
    res = verify(model_file(reduced_band_hz=[50.0, 150.0]), ideal_log)
    assert res.band_hz == (50.0, 150.0) and "fit band" in res.band_source and "coherence" in res.band_source
    # the fit band ends at the highest estimate with input energy (the sweep's first 0.1 s lies
    # under the rising flank of Welch's first Hann segment: the estimates above 149 Hz carry less
    # than MIN_INPUT_FRACTION of the force's peak power)
    assert res.fit_band.band_hz == (50.0, min(150.0, res.f_hz[-1])) and "band_hz" in res.fit_band.source
    sel = (res.f_hz >= 50.0) & (res.f_hz <= 150.0)
    assert res.fit_band.data_median == pytest.approx(float(np.median(res.attenuation_data[sel])))
    res = verify(model_file(), ideal_log)
    np.testing.assert_allclose(res.fit_band.band_hz, (F_MODE * 2 / 3, F_MODE * 1.5), rtol=1e-12)
    looped = verify(model_file(), ideal_log, VerifyOptions(testbed=DEFAULT_TESTBED))
    s = looped.stability
    top = 1.2 * max(s.frequency_standard_hz, s.frequency_cancellation_hz)
    # from the lowest frequency the force excites: the 3 s record's first DFT bin, below the first estimate
    assert looped.band_hz == (pytest.approx(FS / ideal_log.trials[0].force.size), pytest.approx(top))
    assert looped.band_hz[0] < res.f_hz[0] and "crossover" in looped.band_source
    assert looped.to_dict()["attenuation"]["fit_band"]["band_hz"] == list(res.fit_band.band_hz)


def test_default_band_leaves_out_bins_the_force_does_not_explain(tmp_path):
    """Output noise far above the response beyond 150 Hz: those bins' coherence is below 0.5 and the
    default band's figures leave them out (the noise there would read as an attenuation near 1)."""
    exc = swept_sine(SweepDesign())
    F = np.tile(exc.force_n, (3, 1))
    x = simulate_master(DEFAULT_TESTBED.ideal(), F, FS)
    rng = np.random.default_rng(7)
    from scipy.signal import butter, sosfilt

    noise = sosfilt(butter(4, 150.0, "high", fs=FS, output="sos"), rng.normal(0.0, 2e-5, F.shape), axis=-1)
    rec = Recording(tuple(Trial(f"t{i}", F[i], x[i] + noise[i]) for i in range(3)), FS)
    res = verify(model_file(reduced_band_hz=[50.0, 200.0]), rec)
    kept = res.n_band_bins
    everything = int(np.sum((res.f_hz >= 50.0) & (res.f_hz <= 200.0)))
    assert kept < everything
    coherent = verify(model_file(reduced_band_hz=[50.0, 200.0]), rec, VerifyOptions(band_hz=(50.0, 200.0)))
    assert coherent.n_band_bins == everything  # --band takes every bin


def test_plain_fit_warns_of_the_amplification_near_the_antiresonance_by_default(tmp_path, fixture_log):
    """Issue 12: the plain fit amplifies the internal loop about fivefold near the 38 Hz antiresonance,
    outside its fit band; the default band must see it (model and data alike)."""
    model = tmp_path / "model.json"
    assert CliRunner().invoke(cli, ["fit", str(FIXTURE), "-o", str(model)]).exit_code == 0
    res = verify(load_model(model), fixture_log, VerifyOptions(testbed=DEFAULT_TESTBED))
    for who in ("model", "data"):
        amp = next(w for w in res.warnings if w.startswith(f"{who}: the cancellation amplifies"))
        at = float(amp.split(" at ")[-1].split(" Hz")[0])
        assert 33.0 <= at <= 43.0, amp  # the antiresonance sqrt((km+ku)/(mh+mhand))/2pi = 38 Hz (data/README.md)
        fold = float(amp.split("a ")[-1].split("-fold")[0])
        assert fold >= 4.0, amp
    assert res.fit_band.data_min > 1.0  # in its fit band the model does not amplify


def test_velocity_log_gives_the_position_logs_attenuation(ideal_log):
    """verify reads what fit reads: a velocity log (the same master, the same force, its exact sampled
    velocity) gives the attenuation of the position log, the prediction sampled as that sensor measures."""
    from scipy.signal import cont2discrete, dlsim

    A, B, _, _ = TRUTH.state_space()
    F = ideal_log.trials[0].force
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B[:, :1], np.array([[0.0, 1.0, 0.0, 0.0]]), np.zeros((1, 1))), 1 / FS)
    _, v, _ = dlsim((Ad, Bd, Cd, Dd, 1 / FS), F)
    vel = Recording((Trial("t1", F, v[:, 0]),), FS, output_kind="velocity")
    pos = verify(model_file(), ideal_log, VerifyOptions(band_hz=(50.0, 100.0)))
    got = verify(model_file(), vel, VerifyOptions(band_hz=(50.0, 100.0)))
    # 2 %: the two ETFEs differ by their leakage correction of an unsettled record (the velocity's
    # transient is not the position's), not by the cancellation.
    np.testing.assert_allclose(got.data_at_mode, pos.data_at_mode, rtol=0.02)
    np.testing.assert_allclose(got.data_median, pos.data_median, rtol=0.02)
    assert got.model_at_mode == pytest.approx(pos.model_at_mode, rel=1e-12)  # the model side is the same


@pytest.mark.parametrize("band, fragment", [((100.0, 50.0), "band_hz = (100, 50) Hz is empty"),
                                            ((50.0, 50.0), "band_hz = (50, 50) Hz is empty"),
                                            ((50.0, 2600.0), "above Nyquist (2500 Hz)"),
                                            ((-1.0, 50.0), "the lower edge must be positive"),
                                            ((0.0, 50.0), "the lower edge must be positive")])
def test_bad_bands_are_refused(ideal_log, band, fragment):
    with pytest.raises(ParameterError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        verify(model_file(), ideal_log, VerifyOptions(band_hz=band))


def test_structural_mode_outside_the_band_is_a_warning(ideal_log):
    res = verify(model_file(), ideal_log, VerifyOptions(band_hz=(100.0, 150.0)))
    assert any("structural resonance 71.99 Hz lies outside the band" in w for w in res.warnings)
    assert res.model_at_mode is None and res.data_at_mode is None


def test_band_without_excitation_is_refused(ideal_log):
    with pytest.raises(InputError, match="bin"):
        verify(model_file(), ideal_log, VerifyOptions(band_hz=(1000.0, 1001.0)))


def test_models_without_a_section(ideal_log):
    # No full model: the data-based figures alone, with a warning; no loop analysis.
    res = verify(model_file(full=None), ideal_log, VerifyOptions(band_hz=(50.0, 100.0)))
    # the same estimates (the resolution is the reduced model's mode's without a full model)
    full = verify(model_file(), ideal_log, VerifyOptions(band_hz=(50.0, 100.0),
                                                          resolution_hz=res.estimator.resolution_hz))
    assert res.data_median == full.data_median and np.isnan(res.model_median)
    assert res.to_dict()["attenuation"]["model_median"] is None
    assert any("no full model" in w for w in res.warnings)
    # the loop analysis then runs the reduced model as the device, one mass-spring-damper
    looped = verify(model_file(full=None), ideal_log, VerifyOptions(testbed=DEFAULT_TESTBED))
    assert np.isfinite(looped.stability.lambda_max_standard)
    d = model_dict(TRUTH, None, sample_rate_hz=FS)
    with pytest.raises(InputError, match="no reduced model"):
        verify(model_from_dict(d), ideal_log)


# -------------------------------------------------------------------------------------- stability


def test_loop_stability_matches_sysid_loop(ideal_log):
    res = verify(model_file(), ideal_log, VerifyOptions(testbed=DEFAULT_TESTBED, lam=1.0))
    s = res.stability
    tf = discretize_reduced(reduced(), DEFAULT_TESTBED.loop.rate_hz)
    grid = default_grid(DEFAULT_TESTBED.loop.rate_hz, n=20000)  # verify's grid
    std = lambda_max(TRUTH, DEFAULT_TESTBED, f_hz=grid).lambda_max
    can = lambda_max(TRUTH, DEFAULT_TESTBED, compensation=Compensation(cancel_ba=tf.ba), f_hz=grid).lambda_max
    np.testing.assert_allclose([s.lambda_max_standard, s.lambda_max_cancellation], [std, can], rtol=1e-12)
    # On lambda_max's default 4000-point grid the linear interpolation of the crossing moves it by
    # < 1 % (the cancelled locus turns sharply near its crossing).
    coarse = lambda_max(TRUTH, DEFAULT_TESTBED, compensation=Compensation(cancel_ba=tf.ba)).lambda_max
    np.testing.assert_allclose(s.lambda_max_cancellation, coarse, rtol=0.01)
    assert s.ratio == pytest.approx(s.lambda_max_cancellation / s.lambda_max_standard)
    np.testing.assert_allclose(s.margins_standard.gain_margin, s.lambda_max_standard, rtol=1e-12)  # lam = 1
    # The band was widened to hold the standard loop's limit frequency.
    assert res.band_hz[0] <= s.frequency_standard_hz <= res.band_hz[1]
    if s.ratio < 1:
        assert any(w.startswith("loop:") for w in res.warnings)


def test_the_loop_runs_through_the_models_fitted_latency_and_drive_pole(ideal_log):
    """A fitted delay and drive pole are in the rig's internal loop as they are in the filter: the
    loop analysis sees the master through them (the loop file has none of its own), and
    --without-delay leaves the delay out of both."""
    from dataclasses import replace

    from sysid.chain import Chain, Delay, DrivePole
    from sysid.testbed import DriveParams, SensorParams

    chain = Chain((DrivePole(400.0), Delay(1.2e-3)))
    mf = model_from_dict(model_dict(TRUTH, reduced(), sample_rate_hz=FS, full_chain=chain, reduced_chain=chain))
    grid = default_grid(DEFAULT_TESTBED.loop.rate_hz, n=20000)
    for include_delay, delay_s in ((True, 1.2e-3), (False, 0.0)):
        res = verify(mf, ideal_log, VerifyOptions(testbed=DEFAULT_TESTBED, include_delay=include_delay))
        device = replace(DEFAULT_TESTBED, drive=DriveParams(pole_hz=400.0),
                         sensor=SensorParams(latency_s=delay_s) if delay_s else None)
        std = lambda_max(TRUTH, device, f_hz=grid).lambda_max
        assert res.stability.lambda_max_standard == pytest.approx(std, rel=1e-12)
    # the delay lowers the standard limit below the bare loop's
    bare = lambda_max(TRUTH, DEFAULT_TESTBED, f_hz=grid).lambda_max
    assert verify(mf, ideal_log, VerifyOptions(testbed=DEFAULT_TESTBED)).stability.lambda_max_standard < 0.9 * bare


# -------------------------------------------------------------------------------------------- CLI


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_cli_json_contract_plot_and_min_attenuation(tmp_path, short_log):
    model = write_model(tmp_path / "m.json")
    js, png = tmp_path / "v.json", tmp_path / "fig11.png"
    res = run("verify", model, short_log, "--loop", TESTBED_JSON, "--json", js, "--plot", png,
              "--min-attenuation", 1.5)
    assert res.exit_code == 0, res.output
    assert "PASS" in res.output
    d = json.loads(js.read_text())
    for key in ("band_hz", "model_min", "model_median", "data_min", "data_median"):
        assert key in d["attenuation"]
    for key in ("lambda_max_standard", "lambda_max_cancellation", "ratio"):
        assert isinstance(d["stability"][key], float)
    fit = d["attenuation"]["fit_band"]
    assert isinstance(d["warnings"], list) and d["check"] == {"min_attenuation": 1.5, "passed": True,
                                                              "band_hz": fit["band_hz"],
                                                              "data_median": fit["data_median"]}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    median = fit["data_median"]  # --min-attenuation checks the fit band (without --band)

    # Above the measured median: exit 1 with a clear message, outputs still written (for CI logs).
    res = run("verify", model, short_log, "--loop", TESTBED_JSON, "--json", js, "--min-attenuation", median * 1.01,
              "--force")
    assert res.exit_code == 1
    assert "FAIL: data-based median attenuation" in res.output and "below --min-attenuation" in res.output
    assert json.loads(js.read_text())["check"]["passed"] is False
    # Exactly at the median passes (>=).
    res = run("verify", model, short_log, "--loop", TESTBED_JSON, "--min-attenuation", median * (1 - 1e-9))
    assert res.exit_code == 0


def test_cli_refuses_existing_outputs_and_bad_band_before_work(tmp_path, short_log):
    model = write_model(tmp_path / "m.json")
    js = tmp_path / "v.json"
    js.write_text("{}")
    res = run("verify", model, short_log, "--json", js)
    assert res.exit_code == 1 and "exists" in res.output and js.read_text() == "{}"
    res = run("verify", model, short_log, "--band", 80, 40, "--json", tmp_path / "w.json")
    assert res.exit_code == 2 and "--band = (80, 40) Hz is empty: the upper edge must exceed the lower" in res.output
    assert not (tmp_path / "w.json").exists()
    res = run("verify", model, short_log, "--band", 40, 2600)
    assert res.exit_code == 2 and "Nyquist (2500 Hz)" in res.output  # bad option values: usage errors


def test_cli_refuses_an_exported_filter_on_a_velocity_log(tmp_path):
    force = swept_sine(SweepDesign(duration_s=0.5)).force_n
    log = tmp_path / "vel.h5"
    write_log(log, {"t": (force, np.cumsum(force) * 1e-6)}, sample_rate_hz=FS, output_kind="velocity")
    model = write_model(tmp_path / "m.json")
    assert run("export", model, "-o", tmp_path / "f.json").exit_code == 0
    res = run("verify", model, log, "--filter", tmp_path / "f.json")
    assert res.exit_code == 1 and "verify without --filter" in res.output


def test_cli_verifies_an_exported_filter_and_checks_its_rate(tmp_path, short_log):
    model = write_model(tmp_path / "m.json")
    filt = tmp_path / "f.json"
    assert run("export", model, "-o", filt).exit_code == 0
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert run("verify", model, short_log, "--json", a).exit_code == 0
    res = run("verify", model, short_log, "--filter", filt, "--json", b)
    assert res.exit_code == 0, res.output
    # export and verify share one discretisation: identical figures.
    assert json.loads(a.read_text())["attenuation"] == json.loads(b.read_text())["attenuation"]
    assert run("export", model, "-o", filt, "--rate", 4000, "--force").exit_code == 0
    res = run("verify", model, short_log, "--filter", filt)
    assert res.exit_code == 1 and "filter runs at 4000 Hz but the logs at 5000 Hz" in res.output
    assert run("export", model, "-o", filt, "--force").exit_code == 0
    res = run("verify", model, short_log, "--filter", filt, "--prewarp-hz", 72)
    assert res.exit_code == 2 and "not both" in res.output  # a usage error


def test_log_without_excitation_is_refused_naming_the_file(tmp_path):
    log = tmp_path / "still.h5"
    n = 3000
    write_log(log, {"t0": (np.zeros(n), np.zeros(n))}, sample_rate_hz=FS)
    res = run("verify", write_model(tmp_path / "m.json"), log, "--json", tmp_path / "v.json")
    assert res.exit_code == 1 and str(log) in res.output and "constant" in res.output
    assert not (tmp_path / "v.json").exists()


# ------------------------------------------------------------------- held-out trials against the truth


def _held_out(tmp_path, log: Path, fit_args=()):
    """Fit on all but the last trial of ``log`` (through the CLI), return (model, recording of the last)."""
    rec = read_log(log)
    fit_log, check_log = tmp_path / "fit.h5", tmp_path / "check.h5"
    write_log(fit_log, {t.name: (t.force, t.output) for t in rec.trials[:-1]}, sample_rate_hz=rec.sample_rate_hz,
              output_kind=rec.output_kind)
    write_log(check_log, {rec.trials[-1].name: (rec.trials[-1].force, rec.trials[-1].output)},
              sample_rate_hz=rec.sample_rate_hz, output_kind=rec.output_kind)
    model = tmp_path / "model.json"
    res = CliRunner().invoke(cli, ["fit", str(fit_log), "-o", str(model), *fit_args])
    assert res.exit_code == 0, res.output
    return load_model(model), read_log(check_log)


def _truth_attenuation_at_mode(testbed, result, output_kind: str, prediction) -> float:
    """|H| / |H - P| at the mode (median over the bins within +-5 %), independent of the data: H the testbed's true
    response as its log measures it (zero-order hold, drive pole, latency, sensor high-pass; divided
    by (j w)^n), P the prediction verify subtracted, as the same sensor measures it."""
    from sysid.sampled import zoh_response

    fs = result.filter.sample_rate_hz
    f_mode = result.structural_hz
    f = result.f_hz[np.abs(result.f_hz - f_mode) <= 0.05 * f_mode]  # the bins verify's figure is the median of
    drive, sensor = testbed.drive, testbed.sensor
    chain = chain_of(drive_pole_hz=None if drive is None else drive.pole_hz,
                     highpass=None if sensor is None else (sensor.highpass_hz, sensor.highpass_order))
    n = {"position": 0, "velocity": 1, "acceleration": 2}[output_kind]
    H = zoh_response(*chain.tf(testbed.master_model()), f, fs,
                     delay_s=0.0 if sensor is None else sensor.latency_s, output_order=n)
    return float(np.median(np.abs(H) / np.abs(H - prediction(f))))


@pytest.mark.parametrize("log, testbed_name, fit_args", [
    ("paper-testbed.h5", "default", ()),
    # End to end on the realistic rig (velocity sensor, drive pole, latency, AC coupling): the lead
    # re-checks the figures once the fit models that chain.
    ("realistic-rig.h5", "realistic", ("--delay",)),
])
def test_held_out_trial_attenuation_matches_the_truth(tmp_path, log, testbed_name, fit_args):
    """Issue 11: verify on a trial the model was not fitted to reports a data-based attenuation within
    20 % of the one computed from the testbed's true device and the same prediction (no data)."""
    from dataclasses import replace

    from sysid.cancellation.verify import measurement_filter
    from sysid.io.testbed_file import load_testbed

    model, check = _held_out(tmp_path, DATA / log, fit_args)
    # the prediction as fitted: the split's keys settled (MODEL.json sensor), so verify reads the chain
    # as the truth below does (undeclared, its headline is the worse reading's: 6.84 at the mode on the
    # realistic rig, where the as-fitted prediction truly attenuates 13.9)
    model = replace(model, raw={**model.raw, "sensor": dict.fromkeys(("highpass_hz", "lowpass_hz", "latency_s"))})
    res = verify(model, check)
    meas = measurement_filter(model, res.filter, check.output_kind)
    n = {"position": 0, "velocity": 1, "acceleration": 2}[check.output_kind]
    truth = _truth_attenuation_at_mode(load_testbed(testbed_name), res, check.output_kind,
                                       lambda f: meas.response(f) / (2j * np.pi * f) ** n)
    assert res.n_trials == 1
    print(f"{log}: data-based {res.data_at_mode:.3f}, from the truth {truth:.3f}")
    assert abs(res.data_at_mode / truth - 1) <= 0.20, (res.data_at_mode, truth)
