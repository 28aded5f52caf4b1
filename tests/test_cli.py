"""The command group: version, instant help, error conversion, overwrite protection, record."""

import subprocess
import sys

import h5py
import numpy as np
from click.testing import CliRunner

from cli.main import cli
from sysid import __version__
from sysid.logs import read_log

from .conftest import DATA, ROOT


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
    r = CliRunner().invoke(cli, ["record", "-e", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "o.h5")])
    assert r.exit_code == 1
    assert r.output.strip().count("\n") == 0
    assert r.output.startswith("Error: ") and "missing.h5: no such file" in r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "o.h5").exists()


def test_debug_shows_the_exception(tmp_path):
    r = CliRunner().invoke(cli, ["--debug", "record", "-e", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "o.h5")])
    assert r.exit_code != 0 and r.exception is not None
    assert "no such file" in str(r.exception)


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
        r = runner.invoke(cli, ["record", "-e", str(exc), "-o", str(tmp_path / f"{name}.h5"), "--trials", "2", "--seed", str(seed)])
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
