"""FILTER.json write/read, the Python stepper, MODEL.json validation and `teleid export`."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.signal import bilinear

from cli.main import cli
from sysid.cancellation.filter_design import discretize_reduced
from sysid.errors import InputError
from sysid.io.filter_file import filter_dict, load_filter, write_filter
from sysid.io.model_file import LoopSpec, load_model, model_dict
from sysid.models import ReducedModel
from sysid.sampled import DiscreteFilter
from sysid.testbed import DEFAULT_TESTBED

FS = 5000.0


def truth_reduced() -> ReducedModel:
    full = DEFAULT_TESTBED.master_model()
    m = full.motor_mass
    k = m * (2 * np.pi * full.resonances_hz()[-1]) ** 2
    return ReducedModel(mass=m, damping=2 * 0.05 * np.sqrt(k * m), stiffness=k)


def write_model(path: Path, *, loop=None, **changes) -> Path:
    d = model_dict(DEFAULT_TESTBED.master_model(), truth_reduced(), sample_rate_hz=FS,
                   reduced_band_hz=[40.0, 200.0], loop=loop, reduced_verdict="good")
    d.update(changes)
    path.write_text(json.dumps(d))
    return path


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


# ------------------------------------------------------------------------------------- MODEL.json


def test_model_round_trips(tmp_path):
    mf = load_model(write_model(tmp_path / "m.json", loop=LoopSpec(4000.0, 2)))
    assert mf.full == DEFAULT_TESTBED.master_model()
    assert mf.reduced == truth_reduced()
    assert mf.sample_rate_hz == FS and mf.loop == LoopSpec(4000.0, 2)
    assert mf.band_hz == (40.0, 200.0)
    np.testing.assert_allclose(mf.structural_resonance_hz, 71.99, atol=0.01)  # testbed docstring: ~72 Hz


def _mutated(tmp_path, mutate) -> Path:
    d = model_dict(DEFAULT_TESTBED.master_model(), truth_reduced(), sample_rate_hz=FS)
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    return p


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (lambda d: d.update(schema="teleid-log"), "schema is 'teleid-log'"),
        (lambda d: d.update(schema_version=2), "schema_version 2"),
        (lambda d: d.pop("sample_rate_hz"), "'sample_rate_hz'"),
        (lambda d: d.pop("reduced"), "section 'reduced'"),
        (lambda d: d.update(full=None, reduced=None), "neither"),
        (lambda d: d["reduced"]["parameters"].pop("mass"), "reduced.parameters.mass"),
        (lambda d: d["reduced"]["parameters"].update(mass="heavy"),
         "reduced.parameters.mass = 'heavy' is not a number"),
        (lambda d: d["reduced"]["parameters"].update(damping=0), "reduced.parameters.damping = 0 must be positive"),
        (lambda d: d["reduced"]["parameters"].update(stiffness=-3.0),
         "reduced.parameters.stiffness = -3.0 must be positive"),
        (lambda d: d["full"]["parameters"].update(motor_mass=0.0), "full.parameters.motor_mass = 0.0 must be positive"),
        (lambda d: d["full"]["parameters"].update(user_damping=True),
         "full.parameters.user_damping = True is not a number"),
        (lambda d: d["full"].update(parameters=[1, 2]), "full.parameters must be a JSON object"),
        (lambda d: d.update(full="yes"), "section 'full' must be a JSON object"),
        (lambda d: d["reduced"].update(band_hz=[200, 40]), "reduced.band_hz"),
        (lambda d: d["reduced"].update(band_hz=[40, 4000]), "above Nyquist"),
        (lambda d: d.update(loop={"rate_hz": 5000.0}), "loop.delay_samples"),
        (lambda d: d["full"].update(delay_s=-1e-3), "full.delay_s = -0.001 must lie in [0, 1) s"),
        (lambda d: d.update(loop={"rate_hz": 5000.0, "delay_samples": 1.5}), "whole number"),
    ],
)
def test_model_errors_name_the_field(tmp_path, mutate, fragment):
    p = _mutated(tmp_path, mutate)
    with pytest.raises(InputError) as exc:
        load_model(p)
    msg = str(exc.value)
    assert str(p) in msg and fragment in msg and "\n" not in msg


def test_model_non_finite_number_is_refused(tmp_path):
    d = model_dict(None, truth_reduced(), sample_rate_hz=FS)
    text = json.dumps(d).replace(json.dumps(truth_reduced().mass), "NaN", 1)  # Python's json writes NaN
    p = tmp_path / "nan.json"
    p.write_text(text)
    with pytest.raises(InputError, match=r"reduced.parameters.mass = nan is not finite"):
        load_model(p)


@pytest.mark.parametrize(
    "content, fragment",
    [(b"", "empty file"), (b"  \n", "empty file"), (bytes(range(256)) * 4, "not a UTF-8"),
     (b"{not json", "not valid JSON"), (b"[1, 2]", "JSON object"), (b"[" * 100000, "not valid JSON")],
)
def test_model_bad_files(tmp_path, content, fragment):
    p = tmp_path / "m.json"
    p.write_bytes(content)
    with pytest.raises(InputError, match=fragment):
        load_model(p)
    with pytest.raises(InputError, match="no such file"):
        load_model(tmp_path / "missing.json")


# ------------------------------------------------------------------------------------ FILTER.json


def test_filter_json_round_trips(tmp_path):
    red = truth_reduced()
    tf = discretize_reduced(red, FS, prewarp_hz=72.0)
    written = write_filter(tmp_path / "f.json", tf, provenance={"command": "test"})
    d = json.loads((tmp_path / "f.json").read_text())
    assert d == written
    assert d["schema"] == "teleid-filter" and d["schema_version"] == 1 and d["method"] == "tustin"
    assert d["prewarp_hz"] == 72.0 and d["sample_rate_hz"] == FS and d["a"][0] == 1.0
    assert d["reduced"] == {**red.parameters(), "antiresonance": None}
    filt = load_filter(tmp_path / "f.json")
    # JSON floats are written with repr: the coefficients come back bit for bit.
    np.testing.assert_array_equal(filt.b, tf.b)
    np.testing.assert_array_equal(filt.a, tf.a)
    assert filt.sample_rate_hz == FS and filt.prewarp_hz == 72.0 and filt.reduced == red
    assert filt.method == "tustin" and type(filt) is type(tf)  # one filter class, written and read
    # sos describes the same filter (tf2sos of a biquad: one section equal to (b, a)).
    np.testing.assert_allclose(np.ravel(d["sos"]), list(tf.b) + list(tf.a), rtol=1e-12)


def _filter_file(tmp_path, mutate) -> Path:
    d = filter_dict(discretize_reduced(truth_reduced(), FS))
    mutate(d)
    p = tmp_path / "f.json"
    p.write_text(json.dumps(d))
    return p


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (lambda d: d.update(a=[1.0, -2.0, 1.0201], sos=None), "outside the unit circle"),
        (lambda d: d.update(a=[1.0, -2.0, 1.0201]), "outside the unit circle"),
        (lambda d: d.update(a=[1.0, -1.0, 0.0], sos=None), "on or outside"),
        (lambda d: d.update(a=[2.0] + d["a"][1:], sos=None), "a[0] = 2.0 must be 1"),
        (lambda d: d.update(b=d["b"][:2]), "b has 2 coefficients but a has 3"),
        (lambda d: d.update(b=[1.0, "x", 0.0]), "b[1] = 'x' is not a number"),
        (lambda d: d.update(schema="teleid-model"), "schema is 'teleid-model'"),
        (lambda d: d.update(schema_version=3), "schema_version 3"),
        (lambda d: d.pop("prewarp_hz"), "missing key 'prewarp_hz'"),
        (lambda d: d.pop("delay_s"), "missing key 'delay_s'"),
        (lambda d: d.pop("drive_pole_hz"), "missing key 'drive_pole_hz'"),
        (lambda d: d.update(prewarp_hz=2500.0), "prewarp_hz = 2500.0"),
        (lambda d: d.update(method="thiran"), "method = 'thiran' is not one of tustin, zoh"),
        (lambda d: d.update(method="zoh", prewarp_hz=72.0), "prewarp_hz = 72.0 with method 'zoh'"),
        (lambda d: d.update(delay_s=-1e-3), "delay_s = -0.001 must lie in [0, 0.205"),
        (lambda d: d.update(drive_pole_hz=0.0), "drive_pole_hz = 0.0 must be positive"),
        (lambda d: d.update(sample_rate_hz=0), "sample_rate_hz = 0 must be positive"),
        (lambda d: d.update(sos=[[1, 2, 3, 1, 0, 0]]), "sos does not describe the same filter"),
        (lambda d: d.update(b=[0.0] * 1040, a=[1.0] + [0.0] * 1039, sos=None), "at most 1025"),
    ],
)
def test_load_filter_refuses_bad_files(tmp_path, mutate, fragment):
    p = _filter_file(tmp_path, mutate)
    with pytest.raises(InputError) as exc:
        load_filter(p)
    assert fragment in str(exc.value) and str(p) in str(exc.value)


def test_load_filter_refuses_nan_and_garbage(tmp_path):
    p = tmp_path / "f.json"
    d = filter_dict(DiscreteFilter(*discretize_reduced(truth_reduced(), FS).ba, FS))
    p.write_text(json.dumps(d).replace('"b": [', '"b": [NaN, ', 1).replace(
        '"sos"', '"x"'))
    with pytest.raises(InputError, match="not finite|not a number"):
        load_filter(p)
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff")
    with pytest.raises(InputError, match="UTF-8"):
        load_filter(p)


# ------------------------------------------------------------------------------------------ CLI


def test_export_cli_without_prewarp_writes_scipy_bilinear(tmp_path):
    model = write_model(tmp_path / "m.json")
    out = tmp_path / "f.json"
    res = run("export", model, "-o", out)
    assert res.exit_code == 0, res.output
    d = json.loads(out.read_text())
    b_ref, a_ref = bilinear(*truth_reduced().tf(), fs=5000.0)
    np.testing.assert_array_equal(d["a"], a_ref)
    np.testing.assert_array_equal(d["b"], np.concatenate([b_ref, np.zeros(3 - len(b_ref))]))
    assert d["sample_rate_hz"] == 5000.0 and d["prewarp_hz"] is None
    assert d["provenance"]["command"].startswith("teleid") and d["provenance"]["model"] == str(model)
    assert "Wrote" in res.output
    # Refuses to overwrite without --force, and overwrites with it.
    res = run("export", model, "-o", out)
    assert res.exit_code == 1 and "exists" in res.output
    assert run("export", model, "-o", out, "--force").exit_code == 0


def test_export_cli_rate_precedence_and_prewarp(tmp_path):
    """Default: the loop's rate for a model tuned for that loop, else the log's; --loop-rate overrides."""
    model = write_model(tmp_path / "m.json", loop=LoopSpec(2000.0, 1))
    out = tmp_path / "f.json"
    assert run("export", model, "-o", out).exit_code == 0
    assert json.loads(out.read_text())["sample_rate_hz"] == FS  # not tuned: the log's rate
    tuned = json.loads(model.read_text())
    tuned["reduced"]["tuned_for_loop"] = {"testbed": "loop.json", "prewarp_hz": None}
    model.write_text(json.dumps(tuned))
    res = run("export", model, "-o", out, "--force")
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["sample_rate_hz"] == 2000.0  # the loop it was tuned for
    assert "at 2000 Hz (the loop it was tuned for" in res.output and "warning" not in res.output
    res = run("export", model, "-o", out, "--loop-rate", 8000, "--prewarp-hz", 72, "--force")
    assert res.exit_code == 0, res.output
    d = json.loads(out.read_text())
    assert d["sample_rate_hz"] == 8000.0 and d["prewarp_hz"] == 72.0
    assert d["provenance"]["rate_hz"] == 8000.0 and d["provenance"]["rate_source"] == "the loop rate given"
    filt = load_filter(out)
    np.testing.assert_allclose(filt.response([72.0])[0], truth_reduced().response(72.0), rtol=1e-9)
    # The tuning checked the loop's rate without prewarp: this filter is neither, and export says both.
    warned = [line for line in res.stderr.splitlines() if line.startswith("warning: ")]
    assert len(warned) == 2 and "prewarped at 72 Hz" in warned[0] and "runs at 8000 Hz" in warned[1]


def test_export_rate_is_a_deprecated_alias_of_loop_rate(tmp_path):
    """--rate gives the same filter as --loop-rate, with a warning on stderr naming the new option;
    both at once are a usage error."""
    model = write_model(tmp_path / "m.json")
    new, old = tmp_path / "new.json", tmp_path / "old.json"
    res_new = run("export", model, "-o", new, "--loop-rate", 4000)
    res_old = run("export", model, "-o", old, "--rate", 4000)
    assert res_new.exit_code == 0 and res_old.exit_code == 0, res_old.output
    a, b = json.loads(new.read_text()), json.loads(old.read_text())
    for d in (a, b):
        d["provenance"].pop("command"), d["provenance"].pop("created")
    assert a == b and a["sample_rate_hz"] == 4000.0
    assert "warning" not in res_new.stderr
    (line,) = res_old.stderr.splitlines()
    assert line.startswith("warning: export --rate is deprecated") and "use --loop-rate" in line
    assert res_old.stdout == res_new.stdout.replace(str(new), str(old))
    both = run("export", model, "-o", tmp_path / "x.json", "--rate", 4000, "--loop-rate", 4000)
    assert both.exit_code == 2 and "give only --loop-rate" in both.output and not (tmp_path / "x.json").exists()


def test_export_filter_chooses_the_rate_once_and_says_why(tmp_path):
    """The library picks the rate (given, the tuned loop's, else the log's) and returns the filter at
    that rate with the reason and the tuning's warnings; the CLI only writes what it gets."""
    from sysid.cancellation.filter_design import export_filter

    mf = load_model(write_model(tmp_path / "m.json", loop=LoopSpec(2000.0, 1)))
    plain = export_filter(mf)
    assert (plain.filter.sample_rate_hz, plain.rate_source, plain.warnings) == (FS, "the log's sample rate", ())
    given = export_filter(mf, loop_rate_hz=3000.0)
    assert (given.filter.sample_rate_hz, given.rate_source) == (3000.0, "the loop rate given")
    d = json.loads((tmp_path / "m.json").read_text())
    d["reduced"]["tuned_for_loop"] = {"prewarp_hz": 60.0}
    (tmp_path / "t.json").write_text(json.dumps(d))
    tuned = load_model(tmp_path / "t.json")
    ok = export_filter(tuned, prewarp_hz=60.0)
    assert (ok.filter.sample_rate_hz, ok.rate_source, ok.warnings) == (2000.0, "the loop it was tuned for", ())
    same = export_filter(tuned, loop_rate_hz=4000.0)  # by default the prewarp the tuning checked
    assert same.filter.prewarp_hz == 60.0 and len(same.warnings) == 1 and "for a loop at 2000 Hz" in same.warnings[0]
    off = export_filter(tuned, loop_rate_hz=4000.0, prewarp_hz=0.0)  # NO_PREWARP
    assert off.filter.sample_rate_hz == 4000.0 and off.filter.prewarp_hz is None and len(off.warnings) == 2
    assert "prewarped at 60 Hz" in off.warnings[0] and "for a loop at 2000 Hz" in off.warnings[1]


@pytest.mark.parametrize("prewarp", ["2500", "3000", "-1"])
def test_export_cli_refuses_prewarp_outside_range(tmp_path, prewarp):
    model = write_model(tmp_path / "m.json")
    out = tmp_path / "f.json"
    res = run("export", model, "-o", out, "--prewarp-hz", prewarp)
    assert res.exit_code == 2  # a value out of range: a usage error
    assert res.output.startswith(f"Error: prewarp_hz = {float(prewarp)!r} must be")
    if float(prewarp) >= 2500:
        assert "Nyquist (2500 Hz" in res.output
    assert not out.exists()


def test_export_cli_prewarp_zero_is_none(tmp_path):
    model = write_model(tmp_path / "m.json")
    out = tmp_path / "f.json"
    res = run("export", model, "-o", out, "--prewarp-hz", "0")
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["prewarp_hz"] is None


def test_export_cli_refuses_bad_models_without_output(tmp_path):
    p = _mutated(tmp_path, lambda d: d["reduced"]["parameters"].update(stiffness=0.0))
    out = tmp_path / "f.json"
    res = run("export", p, "-o", out)
    assert res.exit_code == 1 and "reduced.parameters.stiffness = 0.0 must be positive" in res.output
    p = _mutated(tmp_path, lambda d: d.update(reduced=None))
    res = run("export", p, "-o", out)
    assert res.exit_code == 1 and "no reduced model" in res.output
    assert not out.exists()
    assert [x.name for x in tmp_path.iterdir()] == ["bad.json"]  # no temporary left behind


def test_export_cli_refuses_an_existing_header_before_writing_anything(tmp_path):
    model = write_model(tmp_path / "m.json")
    out, hdr = tmp_path / "f.json", tmp_path / "cancel.h"
    hdr.write_text("/* mine */\n")
    res = run("export", model, "-o", out, "--c-header", hdr)
    assert res.exit_code == 1 and str(hdr) in res.output and "exists" in res.output
    assert not out.exists() and hdr.read_text() == "/* mine */\n"
    res = run("export", model, "-o", out, "--c-header", out)
    assert res.exit_code == 1 and "named twice" in res.output


# ---------------------------------------------------------------- the rate, the delay, MATLAB, control


def _chain_model(path: Path, fs_hz: float, chain=None) -> Path:
    from sysid.chain import Chain

    d = model_dict(DEFAULT_TESTBED.master_model(), truth_reduced(), sample_rate_hz=fs_hz, reduced_verdict="good",
                   reduced_chain=chain or Chain())
    path.write_text(json.dumps(d))
    return path


@pytest.mark.parametrize("delayed", [False, True])
def test_a_40_khz_model_exports_at_40_khz_and_at_the_rate_asked(tmp_path, delayed):
    """The default rate is the log's (40 kHz), not 5 kHz; --loop-rate re-discretises the continuous
    model (and re-expresses a fitted delay) at its rate."""
    from sysid.chain import Chain, Delay, DrivePole
    from sysid.sampled import tustin_response, zoh_response

    chain = Chain((DrivePole(400.0), Delay(1.23e-3))) if delayed else None
    model = _chain_model(tmp_path / "m.json", 40_000.0, chain)
    red = truth_reduced()
    for args, fs in (((), 40_000.0), (("--loop-rate", 5000), 5000.0)):
        out = tmp_path / f"f{fs:g}.json"
        res = run("export", model, "-o", out, *args)
        assert res.exit_code == 0, res.output
        assert f"at {fs:g} Hz" in res.output
        filt = load_filter(out)
        assert filt.sample_rate_hz == fs
        f = np.linspace(1.0, fs / 10, 4000)  # below a fifth of Nyquist
        if delayed:
            # The exact sampled chain: within 1 % of the continuous e^{-s tau} Ghat(s) D(s) sampled with
            # the force held (required); it is exact to rounding (1e-8 below).
            num, den = chain.tf(red, sensor=False)
            ref = zoh_response(num, den, f, fs, delay_s=chain.delay_s)
            assert filt.method == "zoh" and abs(filt.delay_s - 1.23e-3) < 1e-15
            assert int(np.flatnonzero(filt.b)[0]) == int(1.23e-3 * fs + 1e-9) + 1
            np.testing.assert_allclose(filt.response(f), ref, rtol=0.01)
            np.testing.assert_allclose(filt.response(f), ref, rtol=1e-8)
        else:
            # Tustin is the continuous model at the warped frequency c tan(w T / 2) at this rate (to
            # rounding): a filter discretised at another rate than it is labelled with fails this.
            assert filt.method == "tustin"
            np.testing.assert_allclose(filt.response(f), tustin_response(*red.tf(), f, fs), rtol=1e-9)
            # Against the plain continuous response Ghat(j w) Tustin is off by its frequency warping,
            # tan(x)/x with x = pi f / fs: ~ 1 - (x / tan x)^2 far above the mode (6.5 % at fs / 10)
            # and the mode's shift near it; 1 % is not reachable with Tustin there.
            # Far above the mode (Ghat ~ 1/(m s^2)) the error is that warping, within 2 %:
            x = np.pi * f / fs
            far = f > 10 * red.resonance_hz
            np.testing.assert_allclose(np.abs(filt.response(f[far]) / red.response(f[far])),
                                       (x[far] / np.tan(x[far])) ** 2, rtol=0.02)


def test_without_delay_leaves_the_fitted_delay_out_and_says_so(tmp_path):
    from sysid.chain import Chain, Delay
    from sysid.sampled import tf_zoh_response

    model = _chain_model(tmp_path / "m.json", 5000.0, Chain((Delay(1.2e-3),)))
    res = run("export", model, "-o", tmp_path / "f.json", "--without-delay")
    assert res.exit_code == 0, res.output
    d = json.loads((tmp_path / "f.json").read_text())
    # The fit compared the sampled chain with the data, so the filter stays that chain, the delay
    # left out: the held-force response of Ghat (not Tustin, which that fit never saw).
    assert d["method"] == "zoh" and d["delay_s"] == 0.0 and len(d["b"]) == 3 and d["b"][0] == 0.0
    filt = load_filter(tmp_path / "f.json")
    f = np.geomspace(1.0, 1000.0, 200)
    np.testing.assert_allclose(filt.response(f), tf_zoh_response(*truth_reduced().tf(), f, 5000.0), rtol=1e-9)
    assert d["chain"] == {"delay_s": 1.2e-3, "drive_pole_hz": None, "drive_rolloff": None, "sensor_latency_s": 0.0,
                          "polarity": 1, "sensor_gain": 1.0, "sensor_highpass": None, "sensor_lowpass": None,
                          "delay_in_filter": False}
    assert "left out (--without-delay)" in res.output
    res = run("export", model, "-o", tmp_path / "g.json")
    g = json.loads((tmp_path / "g.json").read_text())
    assert g["method"] == "zoh" and g["delay_s"] == 1.2e-3 and g["delay_samples"] == pytest.approx(6.0)
    assert g["chain"]["delay_in_filter"] is True and g["b"][:7] == [0.0] * 7


def test_a_long_delay_at_a_high_rate_fits_the_file(tmp_path):
    """3 ms at 40 kHz: 120 samples of delay in b; the file reads back. A whole number of samples
    leaves no fraction: b is z^-121 times the plain ZOH numerator of the third-order chain (two
    coefficients), order 123."""
    from sysid.chain import Chain, Delay, DrivePole

    model = _chain_model(tmp_path / "m.json", 40_000.0, Chain((DrivePole(400.0), Delay(3e-3))))
    assert run("export", model, "-o", tmp_path / "f.json").exit_code == 0
    filt = load_filter(tmp_path / "f.json")
    assert filt.order == 123 and int(np.flatnonzero(filt.b)[0]) == 121


@pytest.mark.parametrize("verdict, accepted", [("good", True), ("poor", False), ("unsupported", False),
                                                (None, False)])
def test_export_refuses_a_model_that_is_not_good_unless_accept_poor(tmp_path, verdict, accepted):
    d = model_dict(DEFAULT_TESTBED.master_model(), truth_reduced(), sample_rate_hz=FS, reduced_verdict=verdict)
    model = tmp_path / "m.json"
    model.write_text(json.dumps(d))
    res = run("export", model, "-o", tmp_path / "f.json")
    assert (res.exit_code == 0) is accepted, res.output
    if not accepted:
        assert res.output.startswith("Error: ") and "--accept-poor" in res.output
        why = "has no quality.verdict" if verdict is None else f"has quality.verdict {verdict!r} (made by hand)"
        assert f"the reduced model {why}; a filter from it may cancel the wrong motion" in res.output
        assert not (tmp_path / "f.json").exists()
        res = run("export", model, "-o", tmp_path / "f.json", "--accept-poor")
        assert res.exit_code == 0 and "warning: " in res.output and "--accept-poor" in res.output


def test_mat_file_has_the_json_filter(tmp_path):
    from scipy.io import loadmat

    from sysid.chain import Chain, Delay, DrivePole
    from sysid.io.filter_mat import read_filter_mat

    model = _chain_model(tmp_path / "m.json", 5000.0, Chain((DrivePole(500.0), Delay(0.5e-3))))
    res = run("export", model, "-o", tmp_path / "f.json", "--mat", tmp_path / "f.mat")
    assert res.exit_code == 0, res.output
    d = json.loads((tmp_path / "f.json").read_text())
    raw = loadmat(tmp_path / "f.mat")  # what MATLAB's load reads: a v5 MAT-file
    np.testing.assert_array_equal(raw["b"].ravel(), d["b"])
    np.testing.assert_array_equal(raw["a"].ravel(), d["a"])
    np.testing.assert_array_equal(raw["sos"], d["sos"])
    m = read_filter_mat(tmp_path / "f.mat")
    assert m["sample_rate_hz"] == 5000.0 and m["method"] == "zoh" and m["delay_s"] == 0.5e-3
    assert np.isnan(m["prewarp_hz"]) and m["mass"] == truth_reduced().mass and m["drive_pole_hz"] == 500.0


def test_discrete_filter_to_python_control(monkeypatch):
    """python-control is optional: with it (here a stand-in recording its arguments) the filter becomes
    a TransferFunction in z with dt = 1/fs; without it, a clear error naming `pip install control`."""
    import sys
    import types

    from sysid.errors import MissingDependencyError

    filt = discretize_reduced(truth_reduced(), FS)
    fake = types.ModuleType("control")
    fake.TransferFunction = lambda num, den, dt: ("tf", num, den, dt)
    monkeypatch.setitem(sys.modules, "control", fake)
    assert filt.to_control() == ("tf", filt.b.tolist(), filt.a.tolist(), 1.0 / FS)
    monkeypatch.setitem(sys.modules, "control", None)  # import control now raises ImportError
    with pytest.raises(MissingDependencyError, match="pip install control"):
        filt.to_control()


def test_a_delay_fitted_at_zero_exports_the_sampled_chain_the_fit_compared(tmp_path):
    """filter_method "zoh" with delay_s 0: the filter is the held-force ZOH of Ghat, not Tustin, and a
    Tustin prewarp is refused."""
    from sysid.sampled import tf_zoh_response

    d = model_dict(DEFAULT_TESTBED.master_model(), truth_reduced(), sample_rate_hz=5000.0, reduced_verdict="good")
    d["reduced"]["filter_method"] = "zoh"
    model = tmp_path / "m.json"
    model.write_text(json.dumps(d))
    assert run("export", model, "-o", tmp_path / "f.json").exit_code == 0
    filt = load_filter(tmp_path / "f.json")
    f = np.geomspace(1.0, 1000.0, 100)
    assert filt.method == "zoh" and filt.delay_s == 0.0
    np.testing.assert_allclose(filt.response(f), tf_zoh_response(*truth_reduced().tf(), f, 5000.0), rtol=1e-9)
    res = run("export", model, "-o", tmp_path / "g.json", "--prewarp-hz", "70")
    assert res.exit_code != 0 and "filter_method 'zoh'" in res.output
    assert not (tmp_path / "g.json").exists()


@pytest.mark.parametrize("delay_samples", [5.99993, 6.00007, 6.5, 0.99999])
@pytest.mark.parametrize("fs_hz", [5000.0, 40_000.0])
def test_sections_keep_a_tiny_first_coefficient_and_run_as_b_and_a(delay_samples, fs_hz, rng):
    """A delay just short of a whole number of samples leaves a first numerator coefficient ~1e-10 of
    the others (1.19986 ms at 5 kHz, fitted on data/realistic-rig.h5): the sections must keep it, not
    advance the filter by a sample, and the file must read back."""
    from scipy.signal import lfilter, sosfilt

    from sysid.chain import Chain, DrivePole
    from sysid.io.filter_file import filter_dict, filter_from_dict, filter_sos
    from sysid.sampled import zoh_filter

    num, den = Chain((DrivePole(400.0),)).tf(truth_reduced(), sensor=False)
    filt = zoh_filter(num, den, fs_hz, delay_s=delay_samples / fs_hz, reduced=truth_reduced())
    sos = filter_sos(filt.b, filt.a)
    force = rng.standard_normal(20_000)
    ref = lfilter(filt.b, filt.a, force)
    np.testing.assert_allclose(sosfilt(sos, force), ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))
    back = filter_from_dict(json.loads(json.dumps(filter_dict(filt))), source="f.json")
    np.testing.assert_array_equal(back.b, filt.b)
