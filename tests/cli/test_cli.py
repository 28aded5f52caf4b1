"""The command group: version, instant help, error conversion, overwrite protection, record."""

import subprocess
import sys

import h5py
import numpy as np
from click.testing import CliRunner

from cli.main import cli
from sysid import __version__
from sysid.io.logs import read_log
from tests.conftest import DATA, ROOT


def test_version():
    r = CliRunner().invoke(cli, ["--version"])
    assert r.exit_code == 0 and __version__ in r.output


def test_help_lists_commands_without_heavy_imports():
    """`teleid --help` must stay instant: no scipy, matplotlib or h5py at import or listing time."""
    code = (
        "import sys; from click.testing import CliRunner; from cli.main import cli; "
        "r = CliRunner().invoke(cli, ['--help']); assert r.exit_code == 0, r.output; "
        "heavy = [m for m in ('scipy', 'matplotlib', 'h5py') if m in sys.modules]; "
        "print(r.output); assert not heavy, heavy"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    for name in ("excite", "record"):
        assert name in out.stdout


def test_project_error_is_one_line_without_traceback(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_text("not HDF5")
    r = CliRunner().invoke(cli, ["record", "-e", str(bad), "-o", str(tmp_path / "o.h5")])
    assert r.exit_code == 1
    assert r.output.strip().count("\n") == 0
    assert r.output.startswith(f"Error: {bad}: ")
    assert "Traceback" not in r.output
    assert not (tmp_path / "o.h5").exists()
    r = CliRunner().invoke(cli, ["record", "-e", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "o.h5")])
    assert r.exit_code == 2 and r.output.strip().count("\n") == 0  # a missing input: a usage error
    assert r.output.startswith("Error: ") and "missing.h5" in r.output


def test_debug_shows_the_exception(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_text("not HDF5")
    r = CliRunner().invoke(cli, ["--debug", "record", "-e", str(bad), "-o", str(tmp_path / "o.h5")])
    assert r.exit_code != 0 and r.exception is not None
    assert str(bad) in str(r.exception)


def test_usage_error_exit_status_2(tmp_path):
    r = CliRunner().invoke(cli, ["excite"])  # -o is required
    assert r.exit_code == 2


def test_outputs_are_never_overwritten_without_force(tmp_path):
    runner = CliRunner()
    out = tmp_path / "exc.h5"
    out.write_bytes(b"precious")
    r = runner.invoke(cli, ["excite", "-o", str(out)])
    assert r.exit_code == 1 and "output exists; use --force" in r.output
    assert out.read_bytes() == b"precious"
    r = runner.invoke(cli, ["excite", "-o", str(out), "--force"])
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:4] == b"\x89HDF"
    assert not list(tmp_path.glob(".teleid-tmp-*"))


def test_record_writes_a_valid_log_deterministically(tmp_path):
    runner = CliRunner()
    exc = tmp_path / "e.h5"
    assert runner.invoke(cli, ["excite", "-o", str(exc), "--duration", "0.5"]).exit_code == 0
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        r = runner.invoke(cli, ["record", "-e", str(exc), "-o", str(tmp_path / f"{name}.h5"), "--trials", "2",
                                "--seed", str(seed)])
        assert r.exit_code == 0, r.output
    a, b, c = (read_log(tmp_path / f"{n}.h5") for n in "abc")
    assert a.n_trials == 2 and a.sample_rate_hz == 5000.0
    np.testing.assert_array_equal(a.trials[1].output, b.trials[1].output)
    assert not np.array_equal(a.trials[1].output, c.trials[1].output)
    assert not np.array_equal(a.trials[0].output, a.trials[1].output)  # independent noise per trial
    with h5py.File(tmp_path / "a.h5") as h5:
        for key in ("tool_version", "command", "testbed", "seed", "created"):
            assert key in h5.attrs


def test_record_plot_is_written(tmp_path):
    runner = CliRunner()
    exc = tmp_path / "e.h5"
    runner.invoke(cli, ["excite", "-o", str(exc), "--duration", "0.5"])
    r = runner.invoke(cli, ["record", "-e", str(exc), "-o", str(tmp_path / "l.h5"), "--plot", str(tmp_path / "f9.png")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "f9.png").read_bytes()[:4] == b"\x89PNG"


def test_record_refuses_a_log_as_excitation():
    r = CliRunner().invoke(cli, ["record", "-e", str(DATA / "paper-testbed.h5"), "-o", "/nonexistent/x.h5"])
    assert r.exit_code == 1 and "schema is 'teleid-log', expected 'teleid-excitation'" in r.output


def test_fit_model_units_follow_the_log(tmp_path):
    """A CSV log of a rotary axis (rad, N m) gives a model in kg m^2, N m/rad, N m s/rad and a
    filter from force [N m] to position [rad]; a log that declares its units (HDF5) refuses a
    contradicting option; a MODEL.json whose units are not short strings is refused."""
    import json

    from sysid.io.logs import write_csv_trial

    rec = read_log([DATA / "paper-testbed.h5"])
    paths = []
    for i, tr in enumerate(rec.trials):
        p = tmp_path / f"t{i}.csv"
        write_csv_trial(p, np.arange(tr.force.size) / rec.sample_rate_hz, tr.force, tr.output)
        paths.append(str(p))
    out = tmp_path / "m.json"
    r = CliRunner().invoke(cli, ["fit", *paths, "-o", str(out), "--position-unit", "rad", "--force-unit", "N m"])
    assert r.exit_code == 0, r.output
    u = json.loads(out.read_text())["units"]
    assert (u["position"], u["force"], u["mass"], u["stiffness"], u["damping"]) == \
        ("rad", "N m", "kg m^2", "N m/rad", "N m s/rad")
    r = CliRunner().invoke(cli, ["export", str(out), "-o", str(tmp_path / "f.json")])
    assert r.exit_code == 0, r.output
    assert "kg m^2" in r.output and "N m/rad" in r.output
    f = json.loads((tmp_path / "f.json").read_text())
    assert (f["input"], f["output"]) == ("force [N m]", "position [rad]")
    r = CliRunner().invoke(cli, ["fit", paths[0], paths[1], "-o", str(tmp_path / "v.json"), "--position-unit", "V",
                                 "--force-unit", "V"])
    assert r.exit_code == 0, r.output
    u = json.loads((tmp_path / "v.json").read_text())["units"]
    assert (u["mass"], u["stiffness"], u["damping"]) == ("V s^2/V", "V/V", "V s/V")
    r = CliRunner().invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "-o", str(tmp_path / "x.json"),
                                 "--position-unit", "rad"])
    assert r.exit_code == 1 and "declares position_unit 'm'" in r.output
    d = json.loads(out.read_text())
    d["units"]["mass"] = "x" * 1000
    (tmp_path / "bad.json").write_text(json.dumps(d))
    r = CliRunner().invoke(cli, ["export", str(tmp_path / "bad.json"), "-o", str(tmp_path / "g.json")])
    assert r.exit_code == 1 and "units.mass" in r.output


def test_output_is_the_output_file_of_fit_and_verify(tmp_path):
    """`--output` names the file a command writes, in fit and verify alike (never a column name that
    would let verify exit 0 and write nothing)."""
    runner = CliRunner()
    model, report = tmp_path / "m.json", tmp_path / "x.json"
    res = runner.invoke(cli, ["fit", str(DATA / "paper-testbed.h5"), "--output", str(model)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(cli, ["verify", str(model), str(DATA / "paper-testbed.h5"), "--output", str(report)])
    assert res.exit_code == 0, res.output
    assert model.exists() and report.exists()
    for command in ("fit", "verify"):
        text = runner.invoke(cli, [command, "--help"]).output
        assert "--input-column" in text and "--output-column" in text
        assert "--input " not in text and "--input," not in text


def test_export_and_testbed_share_one_accept_poor_gate(tmp_path):
    """A model whose verdict is not good is refused by export (its reduced model) and testbed (its
    full model) with the same words, the verdict's reason and the option; with --accept-poor both
    go on and say why in a warning; a good model passes silently."""
    import json

    from sysid.cancellation.filter_design import reduced_from_truth
    from sysid.io.model_file import model_dict
    from sysid.testbed import DEFAULT_TESTBED

    truth = DEFAULT_TESTBED.master_model()
    runner = CliRunner()
    commands = {"export": ("reduced", "a filter from it may cancel the wrong motion"),
                "testbed": ("full", "a testbed from it may simulate another device")}
    for verdict in ("poor", "good"):
        model = tmp_path / f"{verdict}.json"
        d = model_dict(truth, reduced_from_truth(truth), sample_rate_hz=5000.0, reduced_verdict=verdict)
        d["full"]["quality"] = {"verdict": verdict, "reason": "made by hand"}
        model.write_text(json.dumps(d))
        for command, (section, risk) in commands.items():
            out = tmp_path / f"{command}-{verdict}.json"
            res = runner.invoke(cli, [command, str(model), "-o", str(out)])
            if verdict == "good":
                assert res.exit_code == 0 and "warning" not in res.stderr, res.output
                continue
            why = f"{model}: the {section} model has quality.verdict 'poor' (made by hand)"
            assert res.exit_code == 1 and not out.exists()
            assert res.stderr == (f"Error: {why}; {risk}. Fix the identification, or use it anyway with "
                                  "--accept-poor\n")
            res = runner.invoke(cli, [command, str(model), "-o", str(out), "--accept-poor"])
            assert res.exit_code == 0 and out.exists(), res.output
            assert f"warning: {why}; used because of --accept-poor" in res.stderr.splitlines()
