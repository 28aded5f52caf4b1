"""The full fit (sysid.identification.full_fit) and `teleid fit`: accuracy on the fixtures and on random devices, loop
tuning, foreign logs and bad inputs. The reduced fit's own tests are in test_fit_reduced.py."""

import json
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.errors import InputError
from sysid.identification.etfe import etfe, etfe_from_recording
from sysid.identification.full_fit import fit_full
from sysid.io.logs import read_log, write_log
from sysid.models import FULL_PARAMETER_NAMES, ReducedModel
from sysid.sampled import tf_zoh_response, tustin_response, zoh_response
from sysid.simulated_rig import simulate_master
from sysid.teleoperation.internal_loop import master_zoh_response
from sysid.testbed import DEFAULT_TESTBED
from tests.conftest import DATA, FS, fixture_truth, rigid_axis_etfe, sweep

# ------------------------------------------------------------------------------ fixture accuracy


def test_paper_fixture_full_model(paper_fit):
    truth, fr, full, _ = paper_fit
    assert full.supported, full.message
    # Target: resonances within 1 %, masses and stiffnesses within 5 %, dampings within 15 %
    # (measured: 0.07 % and 0.00 %; <= 0.2 %; <= 0.1 %).
    np.testing.assert_allclose(full.resonances_hz, truth.resonances_hz(), rtol=0.01)
    p, t = full.model.parameters(), truth.parameters()
    for name in ("motor_mass", "handle_mass", "transmission_stiffness", "user_stiffness"):
        np.testing.assert_allclose(p[name], t[name], rtol=0.05, err_msg=name)
    for name in ("transmission_damping", "user_damping"):
        np.testing.assert_allclose(p[name], t[name], rtol=0.15, err_msg=name)
    # The reported 1-sigma uncertainties describe the noise, not the ETFE's small deterministic
    # bias: every parameter is within 5 sigma plus 0.5 % of the truth (measured 0.5-5.8 sigma,
    # errors <= 0.2 %).
    for name in FULL_PARAMETER_NAMES:
        assert abs(p[name] - t[name]) < 5 * full.uncertainties[name] + 0.005 * t[name], name


def test_backlash_fixture_resonances():
    path = DATA / "backlash.h5"
    full = fit_full(etfe_from_recording(read_log(path)))
    # The two masses are in the data, but friction and backlash make a linear model miss held-out
    # records by more than the 5 % a good model may (measured 9.0 %; chi_rms against the trials'
    # spread 34): "poor", not "good", and so not supported.
    assert full.structure_supported and full.verdict == "poor" and not full.supported, full.message
    assert full.heldout.systematic > 0.05 and full.quality.numbers["chi_rms"] > 2.0
    # Target: within 3 % with backlash and friction (measured -0.5 % and -1.5 %).
    np.testing.assert_allclose(full.resonances_hz, fixture_truth(path).resonances_hz(), rtol=0.03)


def test_zoh_convention_shows_as_half_a_sample(paper_fit):
    truth, fr, full, _ = paper_fit
    # The log samples the position before the held force acts, so its ETFE lags the continuous
    # response by half a sample (the zero-order hold). Fitted as band-limited data, the continuous
    # model needs exactly that as a delay to explain it (measured 0.508 samples, the zero-latency
    # fixture's ZOH fit 0 samples); the modes then agree (measured 0.003 %).
    wrong = fit_full(replace(fr, intersample="bl"))
    assert wrong.structure == "full+delay" and full.chain.delay_s == 0.0
    np.testing.assert_allclose(wrong.chain.delay_s * FS, 0.5, atol=0.05)
    np.testing.assert_allclose(wrong.resonances_hz, full.resonances_hz, rtol=1e-3)


# -------------------------------------------------------------------------------- property test


def _random_device(rng, nonlinear):
    f1 = np.exp(rng.uniform(np.log(1.0), np.log(10.0)))  # biomechanical mode target [Hz]
    f2 = np.exp(rng.uniform(np.log(30.0), np.log(300.0)))  # structural mode target [Hz]
    mm = np.exp(rng.uniform(np.log(0.05), np.log(0.5)))
    mh = mm * np.exp(rng.uniform(0.0, np.log(5.0)))
    mu = mm * mh / (mm + mh)
    ku, km = (2 * np.pi * f1) ** 2 * (mm + mh), (2 * np.pi * f2) ** 2 * mu
    bu = 2 * rng.uniform(0.15, 0.5) * np.sqrt(ku * (mm + mh))
    bm = 2 * rng.uniform(0.01, 0.06) * np.sqrt(km * mu)
    amp = min(5e-3 * ku, 10.0)  # ~5 mm at low frequency
    master = replace(
        DEFAULT_TESTBED.master, motor_mass=mm, handle_mass=mh, transmission_stiffness=km,
        transmission_damping=bm, encoder_resolution=1e-6, actuator_noise=0.003 * amp,
        force_resolution=amp / 200, force_limit=2 * amp,
        # as on the backlash fixture: friction 5 % of the drive, backlash 18 % of its deflection
        coulomb_friction=0.05 * amp if nonlinear else 0.0, backlash=0.18 * amp / km if nonlinear else 0.0,
    )
    user = replace(DEFAULT_TESTBED.user, stiffness=ku, damping=bu, mass=0.0, drift=5e-5)
    return replace(DEFAULT_TESTBED, master=master, user=user), amp, max(200.0, 2.5 * f2)


@pytest.fixture(scope="module")
def random_devices():
    """(nonlinear, true resonances, FullFit) of 20 random two-mass devices, 4 with friction and backlash."""
    rng = np.random.default_rng(3)
    out = []
    for i in range(20):
        nonlinear = i % 5 == 4  # 4 of 20 with friction and backlash
        tb, amp, f_top = _random_device(rng, nonlinear)
        F = np.tile(sweep(amp, f_top, duration_s=4.0), (3, 1))
        x = simulate_master(tb, F, FS, rng=rng, substeps=5)
        full = fit_full(etfe(F, x, FS))
        out.append((nonlinear, np.array(tb.master_model().resonances_hz()), full))
    return out


@pytest.mark.slow
def test_random_devices_resonances_within_3_percent(random_devices):
    errors = []
    for i, (nonlinear, truth, full) in enumerate(random_devices):
        assert full.structure_supported, f"device {i} ({truth} Hz): {full.message}"
        errors.append(np.max(np.abs(np.array(full.resonances_hz) / truth - 1)))
        print(i, nonlinear, np.round(truth, 2), f"{errors[-1]:.4f}", f"nrmse {full.nrmse:.3f}", full.verdict,
              f"chi {full.quality.numbers['chi_rms']:.2f}")
    # Target: both resonances within 3 % for every device (measured worst 2.1 %, a nonlinear one;
    # linear devices <= 0.6 %, the hand's mode).
    assert max(errors) < 0.03, errors


@pytest.mark.slow
def test_random_devices_structural_mode_and_its_uncertainty(random_devices):
    # Issue 11: the structural resonance within 0.5 % on the devices without friction or backlash
    # (measured <= 0.0051 %), and the true resonances (both modes, every device) inside the reported
    # 2 sigma on at least 90 % of the cases (HAC covariance with the misfit term). Measured 36 of
    # 40: all 32 modes of the linear devices (z <= 1.71); the 4 misses are the structural modes of
    # the devices with friction and backlash (z 5.2-8.7, errors 0.6-2.1 %): the nonlinearity moves
    # the mode off the linear truth, a model error no residual-based sigma contains; 3 of those 4
    # models are "poor", and their verdict says the stated uncertainties exclude it.
    structural = [abs(full.resonances_hz[-1] / truth[-1] - 1) for nonlinear, truth, full in random_devices
                  if not nonlinear]
    assert max(structural) <= 0.005, structural
    z = np.concatenate([np.abs(np.array(full.resonances_hz) - truth) / np.array(full.resonance_uncertainties_hz)
                        for _, truth, full in random_devices])
    print(np.round(np.sort(z), 2))
    assert np.mean(z <= 2.0) >= 0.9, z


# ---------------------------------------------------------------------------- model properties


def test_zoh_response_matches_state_space():
    m = DEFAULT_TESTBED.master_model()
    f = np.geomspace(0.1, 2400, 300)
    # Partial fractions vs matrix exponential: the same ZOH response to rounding (measured 2e-9).
    np.testing.assert_allclose(zoh_response(*m.tf(), f, FS), master_zoh_response(m, f, FS), rtol=1e-7)
    num, den = ReducedModel(0.15, 4.7, 31000.0).tf()
    np.testing.assert_allclose(tf_zoh_response(num, den, f, FS), zoh_response(num, den, f, FS), rtol=1e-12)


def test_cli_fit_then_verify_on_the_fixture(runner, tmp_path):
    # The identification and attenuation targets on data/paper-testbed.h5, through the commands a
    # user runs.
    model, report = tmp_path / "m.json", tmp_path / "v.json"
    res = runner.invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(model)])
    assert res.exit_code == 0, res.output
    lo, hi = json.loads(model.read_text())["reduced"]["band_hz"]
    res = runner.invoke(cli, ["verify", str(model), str(DATA / "paper-testbed.h5"), "--loop",
                              str(DATA / "testbed.json"), "--json", str(report), "--band", str(lo), str(hi)])
    assert res.exit_code == 0, res.output
    v = json.loads(report.read_text())
    # No sign change of Eq. 6 that costs the attenuation anywhere in the reduced model's fit band,
    # from the model or from the data.
    assert not [w for w in v["warnings"] if "changes sign" in w], v["warnings"]
    att = v["attenuation"]
    # Data-based attenuation at the mode >= 3 (measured 12.8), model-based within 20 % of it
    # (measured 12.5).
    assert att["data_at_mode"] >= 3.0
    assert abs(att["model_at_mode"] / att["data_at_mode"] - 1) <= 0.2
    # Stability ratio >= 3 (measured 151 / 5.56 = 27).
    assert v["stability"]["ratio"] >= 3.0
    q = json.loads(model.read_text())["reduced"]["quality"]
    assert q["sign_limit"] == 0.9


def test_pure_mass_damper_has_no_structural_resonance():
    # An EMPS-like rigid axis, 1/(M s^2 + B s): the fit must say so instead of inventing a mode.
    full = fit_full(rigid_axis_etfe())
    assert not full.supported and full.model is None
    assert "no structural resonance" in full.message


def test_delay_term_recovers_a_measurement_latency():
    tb = DEFAULT_TESTBED.ideal()
    F = np.tile(sweep(), (2, 1))
    x = simulate_master(tb, F, FS)
    lag = 2  # samples of encoder latency
    xd = np.concatenate([np.zeros((2, lag)), x[:, :-lag]], axis=1)
    full = fit_full(etfe(F, xd, FS), delay=True)
    # 2 samples = 0.4 ms. The delay shows mostly in the phase at the top of the sweep, where the
    # noise-free ETFE is still off by up to 5 % (untreatable transient, see test_etfe): recovered
    # to 10 % (measured 1.89 samples, 5 %), the resonances to 0.5 % (measured 0.04 %).
    np.testing.assert_allclose(full.chain.delay_s, lag / FS, rtol=0.1)
    np.testing.assert_allclose(full.resonances_hz, tb.master_model().resonances_hz(), rtol=0.005)


# ------------------------------------------------------------------------------------------ CLI


@pytest.fixture
def runner():
    return CliRunner()


def test_cli_writes_the_model_contract(runner, tmp_path):
    out, etfe_out, png = tmp_path / "m.json", tmp_path / "e.h5", tmp_path / "fig10.png"
    res = runner.invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(out), "--etfe-out", str(etfe_out),
                              "--plot", str(png)])
    assert res.exit_code == 0, res.output
    assert "full model" in res.output and "reduced model" in res.output
    assert len(res.output.splitlines()) < 25  # one screen
    d = json.loads(out.read_text())
    assert d["schema"] == "teleid-model" and d["schema_version"] == 1
    assert set(d["units"]) >= {"position", "force", "mass", "stiffness", "damping"}
    assert d["sample_rate_hz"] == FS
    assert set(d["full"]["parameters"]) == set(FULL_PARAMETER_NAMES)
    assert set(d["full"]["uncertainties"]) == set(FULL_PARAMETER_NAMES)
    assert d["full"]["resonances_hz"] == sorted(d["full"]["resonances_hz"])
    assert set(d["full"]["quality"]) >= {"nrmse", "supported", "message"} and d["full"]["quality"]["supported"]
    assert set(d["reduced"]["parameters"]) == {"mass", "damping", "stiffness"}
    assert d["reduced"]["tuned_for_loop"] is None and len(d["reduced"]["band_hz"]) == 2
    assert set(d["provenance"]) >= {"inputs", "options", "tool_version", "created"}
    from sysid.io.model_file import load_model

    mf = load_model(out)  # the reader the other commands use accepts it
    assert mf.full is not None and mf.reduced is not None
    import h5py

    with h5py.File(etfe_out, "r") as h5:
        assert {"f_hz", "response", "magnitude", "phase", "uncertainty"} <= set(h5)
        assert h5["response"].dtype.kind == "c"
    assert png.stat().st_size > 10_000


def test_cli_loop_tuning_beats_the_band_fit_for_every_grip(runner, tmp_path):
    out = tmp_path / "tuned.json"
    res = runner.invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(out), "--loop",
                              str(DATA / "testbed.json")])
    assert res.exit_code == 0, res.output
    d = json.loads(out.read_text())
    t = d["reduced"]["tuned_for_loop"]
    assert t["grip_set"]["n_grips"] == 27 and d["loop"]["rate_hz"] == FS
    # The tuned model must keep every grip more stable than no cancellation and than the band fit
    # (measured worst case 59.7 vs 5.1 uncancelled and 4.4 band fit; nominal 84.3 vs 5.5 and 28.8).
    assert t["lambda_max_worst"] >= t["lambda_max_worst_band_fit"]
    assert t["lambda_max_worst"] > 3 * t["lambda_max_worst_uncompensated"]
    # Eq. 6's sign rule is not imposed for --loop (it costs most of the gain: the sign-safe optimum
    # reaches a worst case of 7.2); both are reported, and the sign-safe model does keep the rule
    # against the fitted full model.
    s = t["sign_rule"]
    assert s["imposed"] is False and s["max_re_ratio_nominal"] > 1.0
    assert t["lambda_max_worst_uncompensated"] < s["lambda_max_worst_sign_safe"] < t["lambda_max_worst"]
    from sysid.io.model_file import load_model

    full = load_model(out).full
    f = np.geomspace(*d["reduced"]["band_hz"], 500)
    safe = ReducedModel(**s["sign_safe_parameters"])
    assert np.max(np.real(tustin_response(*safe.tf(), f, FS) / master_zoh_response(full, f, FS))) <= s["limit"] + 1e-3


def _log(tmp_path, name, force, position):
    path = tmp_path / name
    write_log(path, {f"t{i}": (f, x) for i, (f, x) in enumerate(zip(force, position, strict=True))}, sample_rate_hz=FS)
    return path


@pytest.mark.parametrize("args,message", [
    (["--band", "100", "50"], "empty"),
    (["--band", "100", "3000"], "Nyquist"),
    (["--band", "500", "1000"], "no excitation"),
])
def test_cli_bad_bands(runner, tmp_path, args, message):
    out = tmp_path / "m.json"
    res = runner.invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(out), *args])
    # an empty band or one above Nyquist is a bad option value (a usage error); one without data, the data's
    code = 1 if message == "no excitation" else 2
    assert res.exit_code == code and "Error:" in res.output and message in res.output, res.output
    assert not out.exists()


def test_cli_zero_force_and_too_few_trials(runner, tmp_path):
    F = np.tile(sweep(), (1, 1))
    x = simulate_master(DEFAULT_TESTBED.ideal(), F, FS)
    zero = _log(tmp_path, "zero.h5", np.zeros_like(F), x)
    one = _log(tmp_path, "one.h5", F, x)
    for log, extra, message in [(zero, [], "zero excitation"), (one, ["--smooth", "1"], "too few records")]:
        out = tmp_path / "m.json"
        res = runner.invoke(cli, ["fit", str(log), "-o", str(out), *extra])
        assert res.exit_code == 1 and message in res.output, res.output
        assert not out.exists()


def test_cli_refuses_to_overwrite(runner, tmp_path):
    out = tmp_path / "m.json"
    out.write_text("keep")
    res = runner.invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(out)])
    assert res.exit_code == 1 and "exists" in res.output
    assert out.read_text() == "keep"


# ---------------------------------------------------------------------------------- foreign logs


def _two_mass_record(n=8000):
    F = sweep(duration_s=n / FS)
    return F, simulate_master(DEFAULT_TESTBED.ideal(), F, FS)


def test_mat_v5_variables_and_products(tmp_path):
    import scipy.io

    F, x = _two_mass_record()
    mat = tmp_path / "log.mat"
    scipy.io.savemat(mat, {"u": F[None, :], "y": x[None, :], "time": (np.arange(F.size) / FS)[None, :]})
    rec = read_log(mat, input_name="u", output_name="y")
    assert rec.sample_rate_hz == pytest.approx(FS) and rec.output_kind == "position"
    np.testing.assert_array_equal(rec.trials[0].output, x)
    rec2 = read_log(mat, input_name="u*u", output_name="y")  # products of variables
    np.testing.assert_allclose(rec2.trials[0].force, F * F)
    with pytest.raises(InputError, match="missing variable 'nope'"):
        read_log(mat, input_name="nope", output_name="y")


def _v73(path, variables, link=None):
    import h5py

    with h5py.File(path, "w", userblock_size=512) as h5:
        for k, v in variables.items():
            h5[k] = v
        if link == "soft":
            h5["y2"] = h5py.SoftLink("/y")
        if link == "external":
            h5["y2"] = h5py.ExternalLink("other.h5", "/y")
    with open(path, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(116, b" "))


def test_mat_v73_is_read_and_links_are_refused(tmp_path):
    F, x = _two_mass_record()
    path = tmp_path / "v73.mat"
    _v73(path, {"u": F[:, None], "y": x[:, None]})
    rec = read_log(path, input_name="u", output_name="y", rate_hz=FS)
    np.testing.assert_array_equal(rec.trials[0].force, F)
    for kind in ("soft", "external"):
        bad = tmp_path / f"{kind}.mat"
        _v73(bad, {"u": F[:, None], "y": x[:, None]}, link=kind)
        with pytest.raises(InputError, match="links are refused"):
            read_log(bad, input_name="u", output_name="y2", rate_hz=FS)
    with pytest.raises(InputError, match="--rate"):
        read_log(path, input_name="u", output_name="y")


@pytest.mark.parametrize("content", [b"", b"MATLAB 5.0 MAT-file", None], ids=["empty", "header only", "truncated"])
def test_damaged_mat_is_an_input_error_naming_the_file(tmp_path, content):
    import scipy.io

    path = tmp_path / "bad.mat"
    if content is None:  # a real v5 file cut in the middle of its data
        F, x = _two_mass_record(2000)
        scipy.io.savemat(path, {"u": F[None, :], "y": x[None, :]})
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:
        path.write_bytes(content)
    # scipy raises MatReadError, ValueError, ... on these; the reader must turn every one into
    # the project's InputError with the file's name.
    with pytest.raises(InputError, match="bad.mat"):
        read_log(path, input_name="u", output_name="y", rate_hz=FS)



def test_cli_realistic_rig_finds_its_chain(runner, tmp_path):
    # data/realistic-rig.h5: the default master behind a 400 Hz drive pole and 1.2 ms of latency,
    # an AC-coupled (0.5 Hz, first order) velocity sensor, a multisine. Without any flag every factor
    # of the chain is found (measured 1.200 ms, 398.9 Hz, 0.513 Hz) and both modes come out right
    # (2.986 Hz and 71.99 Hz against 3.001 and 71.99): before the ladder stacked the high-pass on the
    # pole, the unmodelled 9.5 degrees of phase lead at 3 Hz put the hand mode at 3.20 Hz, 10 sigma off.
    from sysid.testbed import bundled_testbed

    truth = bundled_testbed("realistic").master_model().resonances_hz()
    model = tmp_path / "m.json"
    res = runner.invoke(cli, ["fit", str(DATA / "realistic-rig.h5"), "-o", str(model)])
    assert res.exit_code == 0, res.output
    d = json.loads(model.read_text())
    full, red = d["full"], d["reduced"]
    np.testing.assert_allclose(full["delay_s"], 1.2e-3, atol=0.05e-3)  # within 0.05 ms
    np.testing.assert_allclose(full["drive_pole_hz"], 400.0, rtol=0.05)
    assert full["sensor_highpass"]["order"] == 1
    np.testing.assert_allclose(full["sensor_highpass"]["hz"], 0.5, rtol=0.2)
    for fitted, sigma, true in zip(full["resonances_hz"], full["resonance_uncertainties_hz"], truth):
        assert abs(fitted - true) <= 2 * sigma + 1e-3 * true, (fitted, sigma, true)  # within 2 sigma (+0.1 %)
    assert full["delay_detected"] and full["quality"]["verdict"] == "good"
    assert (red["delay_s"], red["drive_pole_hz"]) == (full["delay_s"], full["drive_pole_hz"])
    assert red["quality"]["verdict"] == "good" and red["quality"]["rule"] == "cancellation (two-mass device)"
    assert "intersample: zoh" in res.stdout and "held-out records show it" in res.stdout
    assert "verdict GOOD" in res.stdout


# ------------------------------------------------------------------------------ an accelerometer


def _accelerometer_log(tmp_path, lowpass_hz):
    """The realistic testbed logged by an accelerometer with 3 ms latency, AC-coupled at 20 Hz (order
    2), rolled off at ``lowpass_hz`` (order 2) or not; binary excitation, 10 trials."""
    tb = json.loads((DATA / "testbed-realistic.json").read_text())
    tb["sensor"].update(output_kind="acceleration", latency_s=0.003, highpass_hz=20.0, highpass_order=2)
    if lowpass_hz is not None:
        tb["sensor"].update(lowpass_hz=lowpass_hz, lowpass_order=2)
    (tmp_path / "tb.json").write_text(json.dumps(tb))
    ex, log = str(tmp_path / "ex.h5"), str(tmp_path / "log.h5")
    for args in (["excite", "--shape", "binary", "-o", ex],
                 ["record", "-e", ex, "--testbed", str(tmp_path / "tb.json"), "--trials", "10", "-o", log]):
        r = CliRunner().invoke(cli, args, catch_exceptions=False)
        assert r.exit_code == 0, r.output
    return log, tb["sensor"]


@pytest.mark.slow
@pytest.mark.parametrize("lowpass_hz", [300.0, None])
def test_an_accelerometer_is_fitted_through_its_chain_declared_or_not(tmp_path, lowpass_hz):
    # Undeclared, the reduced model (band 36-288 Hz) fits the AC coupling below its band and the
    # roll-off above it, within 3 % of the 72 Hz mode, and says which factors' role the data cannot
    # tell, with the attenuation under each reading (its verdict the worse reading's); the full model,
    # whose band reaches down into the AC coupling, may not place a fitted corner there, so it is
    # not "good" (the verdict says why) rather than fitted through a sensor filter inside its band.
    # Declared with --sensor, both models are recovered within 3 % and the sensor stays out of the
    # filter (its keys: the declared values).
    log, sensor = _accelerometer_log(tmp_path, lowpass_hz)
    out = str(tmp_path / "m.json")
    r = CliRunner().invoke(cli, ["fit", log, "-o", out], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    red, full = json.loads((tmp_path / "m.json").read_text())["reduced"], json.loads((tmp_path / "m.json").read_text())
    full = full["full"]
    assert red["resonance_hz"] == pytest.approx(72.0, rel=0.03)
    readings = [r["attenuation_median"] for r in red["heldout"]["readings"]]
    assert red["heldout"]["attenuation_median"] == min(readings)
    assert red["quality"]["verdict"] != "good" or min(readings) >= 2.0
    assert len(readings) == 1 or "settle it with --sensor" in r.output
    lo, hi = red["band_hz"]
    for key, inside in (("sensor_highpass", lambda hz: hz > lo), ("sensor_lowpass", lambda hz: hz < hi)):
        assert red[key] is None or not inside(red[key]["hz"]), red[key]
    assert full is None or full["quality"]["verdict"] != "good" or (
        full["sensor_highpass"] is None or full["sensor_highpass"]["hz"] <= full["band_hz"][0])
    (tmp_path / "sensor.json").write_text(json.dumps(sensor))
    out = str(tmp_path / "declared.json")
    r = CliRunner().invoke(cli, ["fit", log, "-o", out, "--sensor", str(tmp_path / "sensor.json")],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "declared.json").read_text())
    full, red = doc["full"], doc["reduced"]
    assert full is not None and full["resonances_hz"][-1] == pytest.approx(72.0, rel=0.03)
    assert red["resonance_hz"] == pytest.approx(72.0, rel=0.03) and red["quality"]["verdict"] == "good"
    assert red["sensor_highpass"] == {"hz": 20.0, "order": 2} and red["sensor_latency_s"] == 0.003
    assert doc["sensor"] == sensor and doc["polarity_source"] == "declared"
    assert red["structure"].count("highpass") == 0  # declared, not fitted
