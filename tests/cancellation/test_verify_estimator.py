"""verify's data figure measures the filter, not its estimator's noise (issue 24, items 1 and 2).

The figure is |H1(y)| / |H1(y - y_hat)| from Welch spectra at the resolution the band needs, beside
the noise ceiling of that estimate; a fitted factor the data cannot place (a sensor high-pass that
may be the device's) is shown under both readings and the worse one is the headline. Checked here:
the estimator against its own noise and against a known filter error; each reading against the
time-domain cancellation it stands for; the printout and the JSON; and the headline against an
independent re-implementation of /work/shared/tools/filter_check.py on simulated rigs and on the
bundled fixtures.
"""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from scipy.signal import csd, freqz, welch

from cli.main import cli
from sysid.cancellation.filter_design import model_filter, reduced_from_truth
from sysid.cancellation.verify import VerifyOptions, model_responses, verify
from sysid.chain import Chain, SensorHighpass
from sysid.io.logs import write_log
from sysid.io.model_file import model_dict, model_from_dict
from sysid.io.recording import Recording, Trial
from sysid.models import ReducedModel
from sysid.simulated_rig import Rig, simulate_rig
from sysid.testbed import DEFAULT_TESTBED
from sysid.waveforms import random_binary_wave, swept_sine_wave
from tests.conftest import DATA

FS = 5000.0
F0, ZETA = 150.0, 0.05  # the simulated single mode
TRUTH = DEFAULT_TESTBED.master_model()  # the two-mass master, structural mode 72 Hz


def mode(f0: float = F0, zeta: float = ZETA, mass: float = 0.05) -> ReducedModel:
    k = mass * (2 * np.pi * f0) ** 2
    return ReducedModel(mass, 2 * zeta * np.sqrt(k * mass), k)


def reduced_model(red: ReducedModel, chain: Chain | None = None, **kw):
    return model_from_dict(model_dict(None, red, sample_rate_hz=FS, reduced_chain=chain, **kw), source="MODEL.json")


def binary_force(seed: int, trials: int = 5, duration_s: float = 4.0, hold: int = 4) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([random_binary_wave(round(duration_s * FS), hold, rng) for _ in range(trials)])


def exact_logs(device: ReducedModel, noise_rel: float, seed: int) -> Recording:
    """Position logs of ``device`` exactly as its own cancellation filter predicts them (the filter
    verify discretises, run by lfilter), random binary force, white output noise of ``noise_rel``
    of the output's standard deviation."""
    F = binary_force(seed)
    x = model_filter(reduced_model(device), FS).lfilter(F)
    x = x + noise_rel * np.std(x) * np.random.default_rng(seed + 1).standard_normal(x.shape)
    return Recording(tuple(Trial(f"t{i}", F[i], x[i]) for i in range(len(F))), FS)


# ------------------------------------------------------------------------------ the estimator


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_an_exact_filter_scores_the_noise_ceiling_and_is_called_noise_limited(seed):
    # The device is its own filter, so y - y_hat is the output noise alone: the figure is the
    # estimator's, and the ceiling must predict it. 300 estimates at 1.5 Hz over 50-500 Hz (a tenth
    # of the 15 Hz half-power width), 47 averages each; the sample median of 300 such ratios spreads
    # by about 7 % (30 seeds: 0.96 +- 0.07 of the ceiling), so 25 % is over 3 sigma.
    res = verify(reduced_model(mode()), exact_logs(mode(), 0.2, seed), VerifyOptions(band_hz=(50.0, 500.0)))
    assert res.estimator.resolution_hz == pytest.approx(0.1 * 2 * ZETA * F0, rel=1e-3)  # the reduced model's mode
    assert res.estimator.averages > 40
    assert abs(res.data_median / res.ceiling_median - 1) <= 0.25, (res.data_median, res.ceiling_median)
    assert res.noise_limited


@pytest.mark.parametrize("shift", [0.97, 1.02])
@pytest.mark.parametrize("band", [(120.0, 187.5), (50.0, 500.0)])
def test_a_known_filter_error_is_measured_as_the_analytic_attenuation(shift, band):
    # The filter is the device with its resonance moved by -3 % or +2 % (the relative error
    # |G - Ghat| / |G| is 0.3-1 around the mode, under 1 % far above it); with 0.1 % output noise
    # the ceiling is far above the figure, and the figure is the analytic median of |G| / |G - Ghat|
    # over the same estimates (both discretised as verify discretises). Measured: within 0.8 %
    # (noise-free: 0.01 %). At 1 % noise the wide band's median is 20 % low: above 300 Hz, where
    # |G| and so each estimate's ceiling fall and the analytic figure is 157, the estimates are at
    # their ceiling while the band's median ceiling stays 7 times its figure.
    res = verify(reduced_model(mode(F0 * shift)), exact_logs(mode(), 0.001, seed=5), VerifyOptions(band_hz=band))
    sel = (res.f_hz >= band[0]) & (res.f_hz <= band[1])
    G = model_filter(reduced_model(mode()), FS).response(res.f_hz[sel])
    G_hat = model_filter(reduced_model(mode(F0 * shift)), FS).response(res.f_hz[sel])
    analytic = float(np.median(np.abs(G) / np.abs(G - G_hat)))
    print(f"shift {shift}, {band}: verify {res.data_median:.4g}, analytic {analytic:.4g}, "
          f"ceiling {res.ceiling_median:.4g}")
    assert res.ceiling_median > 5 * res.data_median and not res.noise_limited
    assert res.data_median == pytest.approx(analytic, rel=0.10)


# ------------------------------------------------------------------------------- the readings


HIGHPASS = SensorHighpass(5.0, 2)  # the AC coupling of the velocity sensor, fitted (not declared)


@pytest.fixture(scope="module")
def ac_coupled_log() -> Recording:
    """The two-mass master logged by an AC-coupled velocity sensor (2nd-order Butterworth at 5 Hz:
    5.6 deg of phase at the 72 Hz mode), random binary force, 0.5 % output noise."""
    rig = Rig(plant=TRUTH, output_kind="velocity", highpass_hz=HIGHPASS.hz, highpass_order=HIGHPASS.filter_order)
    F = binary_force(11)
    y = simulate_rig(rig, F, FS)
    y = y + 0.005 * np.std(y) * np.random.default_rng(12).standard_normal(y.shape)
    return Recording(tuple(Trial(f"t{i}", F[i], y[i]) for i in range(len(F))), FS, output_kind="velocity")


def two_mass_model(chain: Chain, **kw):
    """The true master as the full model, its structural mode as the reduced one (the filter)."""
    return model_from_dict(model_dict(TRUTH, reduced_from_truth(TRUTH), sample_rate_hz=FS, full_chain=chain,
                                      reduced_chain=chain, **kw), source="MODEL.json")


def test_each_reading_is_the_cancellation_it_stands_for(ac_coupled_log):
    # Read as the device's, the high-pass is seen by the loop's encoder and left out of the filter:
    # the prediction is y_hat / S, what a model without the high-pass predicts for this log. verify
    # gets it by H1(y - y_hat) - (1/S - 1) M on the as-fitted estimates; the time-domain cancellation
    # of the model without it must give the same figure (measured: equal to 0.1 %; the correction
    # leaves out Welch's own smearing of the prediction). On the model side the device's response
    # becomes Gf S, Ghat stays.
    band = VerifyOptions(band_hz=(58.0, 90.0))
    res = verify(two_mass_model(Chain((HIGHPASS,))), ac_coupled_log, band)
    plain = verify(two_mass_model(Chain()), ac_coupled_log, band)
    fitted, moved = res.readings
    assert fitted.reading == "as fitted" and moved.reading == "the sensor high-pass as the device's"
    assert plain.readings[0].reading == "as fitted" and len(plain.readings) == 1
    np.testing.assert_allclose(moved.data_median, plain.data_median, rtol=0.01)
    sel = (res.f_hz >= 58.0) & (res.f_hz <= 90.0)
    Gf, _ = model_responses(two_mass_model(Chain((HIGHPASS,))), res.filter, res.f_hz[sel])
    Gf_s = Gf * HIGHPASS.response(res.f_hz[sel])
    direct = float(np.median(np.abs(Gf_s) / np.abs(Gf_s - res.filter.response(res.f_hz[sel]))))
    np.testing.assert_allclose(moved.model_median, direct, rtol=1e-9)
    # the headline is the worse reading (here the one as fitted: the filter's own error and the
    # high-pass's phase add up; read as the device's, the high-pass offsets part of that error),
    # and so is what --min-attenuation checks
    print(f"as fitted {fitted.data_median:.3g}, high-pass as the device's {moved.data_median:.3g}")
    assert res.data_median == min(fitted.data_median, moved.data_median)
    assert res.check_figures.data_median == res.data_median
    assert max(fitted.data_median, moved.data_median) > 1.3 * res.data_median  # the reading matters here


def test_a_declared_factor_is_taken_as_given(ac_coupled_log):
    # A high-pass declared with ``teleid fit --sensor`` (MODEL.json's "sensor" names its key) is the
    # sensor's: one reading, the one as fitted.
    band = VerifyOptions(band_hz=(58.0, 90.0))
    fitted = verify(two_mass_model(Chain((HIGHPASS,))), ac_coupled_log, band)
    declared = two_mass_model(Chain((HIGHPASS,)))
    declared = model_from_dict({**declared.raw, "sensor": {"highpass_hz": HIGHPASS.hz, "highpass_order": 2}})
    res = verify(declared, ac_coupled_log, band)
    assert [r.reading for r in res.readings] == ["as fitted"]
    assert res.data_median == fitted.readings[0].data_median


# ----------------------------------------------------------------------------------- the CLI


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def write_recording(path: Path, rec: Recording) -> Path:
    write_log(path, {t.name: (t.force, t.output) for t in rec.trials}, sample_rate_hz=rec.sample_rate_hz,
              output_kind=rec.output_kind)
    return path


def test_cli_prints_the_ceiling_the_split_and_the_worse_reading(tmp_path, ac_coupled_log):
    model = tmp_path / "model.json"
    model.write_text(json.dumps(two_mass_model(Chain((HIGHPASS,)), reduced_verdict="good").raw))
    log = write_recording(tmp_path / "log.h5", ac_coupled_log)
    out = tmp_path / "verify.json"
    res = run("verify", model, log, "--band", 58, 90, "--json", out, "--min-attenuation", 1)
    assert res.exit_code == 0, res.output
    att = json.loads(out.read_text())["attenuation"]
    assert set(att["estimator"]) == {"method", "resolution_hz", "averages"}
    assert att["estimator"]["method"] == "welch-h1"
    assert [sorted(r) for r in att["readings"]] == [["data_median", "model_median", "reading"]] * 2
    worse = min(att["readings"], key=lambda r: r["data_median"])
    assert att["data_median"] == worse["data_median"] and att["noise_limited"] is False
    assert att["data_ceiling_median"] > att["data_median"]
    text = res.output
    ceiling_line = next(line for line in text.splitlines() if "noise ceiling of the data's estimate" in line)
    assert f"{att['data_ceiling_median']:.3g}" in ceiling_line
    assert "the sensor high-pass (5 Hz, fitted as the sensor's)" in text and '"highpass_hz"' in text
    assert "as fitted: " in text and f"{worse['reading']}: {worse['data_median']:.3g}" in text
    assert "PASS" in text and f"the worse reading: {worse['reading']}" in text


def test_cli_says_noise_limited_at_least(tmp_path):
    model = tmp_path / "model.json"
    model.write_text(json.dumps(reduced_model(mode(), reduced_verdict="good").raw))
    log = write_recording(tmp_path / "log.h5", exact_logs(mode(), 0.2, seed=1))
    res = run("verify", model, log, "--band", 50, 500, "--json", tmp_path / "v.json")
    assert res.exit_code == 0, res.output
    att = json.loads((tmp_path / "v.json").read_text())["attenuation"]
    assert att["noise_limited"] is True
    assert f"noise-limited: at least {att['data_median']:.3g}" in res.output
    assert len(att["readings"]) == 1  # nothing to settle


# ------------------------------------------------------- against the independent check (filter_check.py)


def filter_check(filter_path: Path, band_hz, logs, *, period: int | None = None) -> tuple[float, float]:
    """/work/shared/tools/filter_check.py's figures, re-implemented with numpy and scipy alone (no
    teleid code between the files and the numbers): H1 from scipy's Welch spectra (0.5 s Hann
    segments, 50 % overlap), cross- and auto-spectra summed over every trial of the HDF5 logs,
    converted to position (divided by (j w)^n), the chain's polarity applied; against freqz of
    FILTER.json's b, a, the median over the band of |X| / |X - Xh| without the chain's sensor
    factors and of |X| / |X - Xh S| through them (S its high-pass, low-pass and latency). Returns
    (without, through). With ``period`` (a periodic force of that many samples) the segments are
    instead its whole periods after the first, unwindowed, and the band's lines with force energy
    are kept, as tests/cli/test_verify_independent.py estimates H1 of a multisine."""
    flt = json.loads(Path(filter_path).read_text())
    b, a, fs = np.asarray(flt["b"], float), np.asarray(flt["a"], float), float(flt["sample_rate_hz"])
    chain = flt.get("chain") or {}
    segments = {"nperseg": int(0.5 * fs)} if period is None else \
        {"window": "boxcar", "nperseg": period, "noverlap": 0, "detrend": False}
    pxy = pxx = 0.0
    for path in logs:
        with h5py.File(path) as h5:
            kind = str(h5.attrs.get("output_kind", "position"))
            for g in h5["trials"].values():
                # the output dataset is named by its kind in a teleid log ("velocity", ...); the script
                # reads "position" alone, which such a log lacks (a KeyError there)
                u, y = np.asarray(g["force"], float), np.asarray(g[kind if kind in g else "position"], float)
                u, y = (u, y) if period is None else (u[period:], y[period:])
                f, p = csd(u, y, fs=fs, **segments)
                pxy, pxx = pxy + p, pxx + welch(u, fs=fs, **segments)[1]
    band = (f >= band_hz[0]) & (f <= band_hz[1]) & (f > 0)
    if period is not None:
        band &= pxx > 1e-6 * np.max(pxx)
    w = 2 * np.pi * f[band]
    order = {"position": 0, "velocity": 1, "acceleration": 2}[kind]
    X = chain.get("polarity", 1) * pxy[band] / pxx[band] / (1j * w) ** order
    Xh = freqz(b, a, worN=w / fs)[1]
    S = np.exp(-1j * w * (chain.get("sensor_latency_s") or 0.0)) * np.ones_like(w, complex)
    for key, high in (("sensor_highpass", True), ("sensor_lowpass", False)):
        part = chain.get(key)
        if part:
            c, s = 2 * np.pi * part["hz"], 1j * w
            if part["order"] == 1:
                S *= (s if high else c) / (s + c)
            else:
                S *= (s * s if high else c * c) / (s * s + np.sqrt(2) * c * s + c * c)
    return float(np.median(np.abs(X) / np.abs(X - Xh))), float(np.median(np.abs(X) / np.abs(X - Xh * S)))


def verify_cli(model: Path, logs, band_hz, tmp_path: Path) -> tuple[dict, Path]:
    """verify's JSON ``attenuation`` on the logs over the band (through the CLI), and the filter
    ``teleid export`` makes of the model; the ceiling is printed, and far above the figure."""
    filt = tmp_path / "filter.json"
    assert run("export", model, "-o", filt, "--force").exit_code == 0
    out = tmp_path / "verify.json"
    res = run("verify", model, *logs, "--band", *band_hz, "--json", out, "--force")
    assert res.exit_code == 0, res.output
    att = json.loads(out.read_text())["attenuation"]
    assert "noise ceiling of the data's estimate" in res.output
    # Neither estimator is noise-limited, so both read the filter: verify's ceiling is at least 3
    # times its figure, and filter_check's 0.5 s segments average at least as much as verify's
    # (its resolution, 2 Hz, is coarser in every case here).
    assert att["data_ceiling_median"] > 3 * att["data_median"] and att["estimator"]["resolution_hz"] < 2.0
    return att, filt


def compared(att: dict, independent: tuple[float, float]) -> float:
    """The independent check's worse reading, after printing both sides."""
    print(f"verify {att['data_median']:.4g} ({[round(r['data_median'], 4) for r in att['readings']]}, "
          f"ceiling {att['data_ceiling_median']:.3g}, {att['estimator']['resolution_hz']:.3g} Hz); "
          f"filter_check without {independent[0]:.4g}, through {independent[1]:.4g}")
    return min(independent)


def _rig_files(tmp_path: Path, force: np.ndarray, seed: int) -> tuple[Rig, Path, Path]:
    """A single mode (150 Hz, zeta 0.04) logged by an AC-coupled velocity sensor (2nd order at 8 Hz,
    4.3 deg at the mode) with 1 % output noise, and the model a fit might make of it: the mode 1 %
    high, the high-pass fitted as the sensor's (undeclared, so both readings count)."""
    rig = Rig(plant=mode(zeta=0.04), output_kind="velocity", highpass_hz=8.0, highpass_order=2)
    y = simulate_rig(rig, force, FS)
    y = y + 0.01 * np.std(y) * np.random.default_rng(seed).standard_normal(y.shape)
    log = write_recording(tmp_path / "rig.h5", Recording(tuple(Trial(f"t{i}", force[i], y[i])
                                                               for i in range(len(force))), FS, output_kind="velocity"))
    model = tmp_path / "model.json"
    model.write_text(json.dumps(reduced_model(mode(1.01 * F0, zeta=0.04), Chain((SensorHighpass(8.0, 2),)),
                                              reduced_verdict="good").raw))
    return rig, model, log


def true_attenuations(rig: Rig, model: Path, f_hz) -> list[float]:
    """Under each reading, the median over ``f_hz`` of |H| / |H - m M| from the rig's exact sampled
    response H (no data): M the model's prediction as its chain measures it, m the reading's
    multiplier."""
    from sysid.cancellation.verify import measurement_filter
    from sysid.io.model_file import load_model
    from sysid.simulated_rig import rig_response

    mf = load_model(model)
    M = measurement_filter(mf, model_filter(mf, FS), rig.output_kind).response(f_hz)
    H = rig_response(rig, f_hz, FS)
    return [float(np.median(np.abs(H) / np.abs(H - r.multiplier(f_hz) * M)))
            for r in mf.reduced_chain.readings(mf.settled)]


@pytest.mark.parametrize("protocol", ["binary", "sweep"])
def test_the_headline_is_the_independent_checks_worse_reading_on_simulated_rigs(tmp_path, protocol):
    # Random binary: five 4 s trials, a new sign every 4 samples. Swept: three 4 s log sweeps
    # 2 -> 600 Hz (10 ms fades), the same force with new noise. Band 0.8-1.25 x the mode, whose
    # half-power width, 12 Hz, filter_check's 2 Hz resolves. Measured: binary 7.66 against 7.95,
    # sweep 7.72 against 7.41; the rig's exact response gives 7.75 (under the worse reading).
    if protocol == "binary":
        force = binary_force(21)
    else:
        force = np.tile(swept_sine_wave(4.0, FS, 2.0, 600.0, shape="log", fade_s=0.01), (3, 1))
    rig, model, log = _rig_files(tmp_path, force, seed=22)
    band = (120.0, 187.5)
    att, filt = verify_cli(model, [log], band, tmp_path)
    assert att["data_median"] == pytest.approx(compared(att, filter_check(filt, band, [log])), rel=0.10)
    truth = min(true_attenuations(rig, model, np.linspace(*band, 200)))
    print(f"the rig's exact response: {truth:.4g}")
    assert att["data_median"] == pytest.approx(truth, rel=0.10)
    assert att["data_median"] > 2.0  # the filter does attenuate: not a comparison of two failures


def _fixture_truth(testbed: str, model: Path, band) -> float:
    """The exported filter's true attenuation over ``band`` on a fixture's (linear) testbed device."""
    from sysid.io.testbed_file import load_testbed
    from sysid.simulated_rig import rig_from_testbed

    return min(true_attenuations(rig_from_testbed(load_testbed(testbed)), model, np.linspace(*band, 400)))


def test_the_headline_is_the_truth_on_the_paper_fixture(tmp_path, paper_model):
    # The fit of data/paper-testbed.h5 (3 trials of the paper's sweep) on its own trials; no sensor
    # factor is fitted there (a position log), so both checks have one reading. Band 0.8-1.25 x
    # the reduced model's resonance. Measured: verify 9.54, the testbed's exact response 9.18;
    # filter_check 11.9 (test_the_independent_check_on_the_sweep_fixtures).
    f_r = json.loads(paper_model.read_text())["reduced"]["resonance_hz"]
    band = (0.8 * f_r, 1.25 * f_r)
    att, filt = verify_cli(paper_model, [DATA / "paper-testbed.h5"], band, tmp_path)
    assert att["data_median"] == pytest.approx(_fixture_truth("default", paper_model, band), rel=0.10)


@pytest.mark.xfail(strict=True, reason="on the two sweep fixtures filter_check's 0.5 s Hann segments overstate a good "
                                       "filter: paper 11.9 and backlash 9.03 where verify gives 9.54 and 4.51 and "
                                       "the testbeds' exact responses 9.2 and 5.0 (the backlash fixture's linear part)")
@pytest.mark.parametrize("log", ["paper-testbed.h5", "backlash.h5"])
def test_the_independent_check_on_the_sweep_fixtures(tmp_path, log, paper_model):
    # the paper fixture as teleid fit fits it (with --delay its filter is weaker: 10 % agreement)
    model = paper_model if log == "paper-testbed.h5" else _fitted(tmp_path, log, None)
    f_r = json.loads(model.read_text())["reduced"]["resonance_hz"]
    band = (0.8 * f_r, 1.25 * f_r)
    att, filt = verify_cli(model, [DATA / log], band, tmp_path)
    assert att["data_median"] == pytest.approx(compared(att, filter_check(filt, band, [DATA / log])), rel=0.10)


def _fitted(tmp_path: Path, log: str, sensor: dict | None) -> Path:
    model = tmp_path / "model.json"
    args = ["fit", DATA / log, "-o", model, "--delay"]
    if sensor is not None:
        (tmp_path / "sensor.json").write_text(json.dumps(sensor))
        args += ["--sensor", tmp_path / "sensor.json"]
    res = run(*args)
    assert res.exit_code == 0, res.output
    return model


def test_the_headline_is_the_truth_on_the_backlash_fixture(tmp_path):
    # Three trials of the paper's sweep on the testbed with backlash and Coulomb friction, a
    # position log, against the exact response of the testbed's linear part, which leaves both out
    # (hence 15 %). Measured: verify 4.51, the linear device 5.03 (-10 %); filter_check 9.03
    # (test_the_independent_check_on_the_sweep_fixtures).
    model = _fitted(tmp_path, "backlash.h5", None)
    f_r = json.loads(model.read_text())["reduced"]["resonance_hz"]
    band = (0.8 * f_r, 1.25 * f_r)
    att, filt = verify_cli(model, [DATA / "backlash.h5"], band, tmp_path)
    assert att["data_median"] == pytest.approx(_fixture_truth("backlash", model, band), rel=0.15)


def test_the_headline_is_the_independent_checks_on_the_realistic_rig_fixture(tmp_path):
    """The realistic rig: a velocity log through a drive pole, a 1.2 ms latency and a 0.5 Hz AC
    coupling (data/README.md) of a random-phase multisine, 4 periods of 1 s with a line every 1 Hz.
    The fit finds the drive pole and the high-pass; the sensor file says the sensor has no low-pass,
    so the pole is the device's and the high-pass alone is unsettled, as filter_check reads it.

    filter_check's 0.5 s Hann segments do not resolve the 72 Hz mode here (half-power width 3.5 Hz,
    a main lobe of +-4 Hz over 1 Hz lines): its H1 is the mode smoothed over lines, and X - Xh
    keeps that smoothing where verify's y - y_hat cancels it (measured: 3.20, the testbed's exact
    response 3.74-3.81 on 0.44-2 Hz grids). A periodic force needs no window: the same computation
    over whole periods after the first, at the lines, gives 3.78 against verify's 3.81.
    """
    from sysid.io.testbed_file import load_testbed
    from sysid.simulated_rig import rig_from_testbed

    log = DATA / "realistic-rig.h5"
    model = _fitted(tmp_path, "realistic-rig.h5", {"lowpass_hz": None})
    f_r = json.loads(model.read_text())["reduced"]["resonance_hz"]
    band = (0.8 * f_r, 1.25 * f_r)
    att, filt = verify_cli(model, [log], band, tmp_path)
    print(f"filter_check with 0.5 s segments: {min(filter_check(filt, band, [log])):.4g}")
    independent = compared(att, filter_check(filt, band, [log], period=5000))
    assert att["data_median"] == pytest.approx(independent, rel=0.10)
    truth = min(true_attenuations(rig_from_testbed(load_testbed("realistic")), model, np.linspace(*band, 200)))
    print(f"the testbed's exact response: {truth:.4g}")
    assert att["data_median"] == pytest.approx(truth, rel=0.10)
