"""The one error contract of every subcommand (cli/main.py, README "Errors"): a usage error (an input
file that does not exist, a bad option value, an empty range) exits 2 with one ``Error:`` line; bad
data exit 1 with one ``Error: <file>:`` line; Ctrl-C exits 130 with one line and leaves nothing."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

import sysid.io.atomic
from cli.main import COMMANDS, INTERRUPTED, cli
from tests.conftest import DATA

LOG = str(DATA / "paper-testbed.h5")
SWEEP = str(DATA / "paper-sweep.h5")


def _one_line(res) -> str:
    """The single line a failing command writes: on stderr, nothing else there or on stdout."""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, f"exit {res.exit_code}, stderr of {len(lines)} lines:\n{res.stderr}"
    assert "Usage:" not in res.output and "Traceback" not in res.output, res.output
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory, paper_model, paper_filter):
    """Inputs each case needs: the fitted model and filter, and files whose contents are garbage."""
    d = tmp_path_factory.mktemp("contract")
    (d / "garbage.json").write_text("{not json")
    (d / "garbage.h5").write_bytes(b"not an hdf5 file at all\n" * 10)
    return {"model": str(paper_model), "filter": str(paper_filter), "garbage_json": str(d / "garbage.json"),
            "garbage_h5": str(d / "garbage.h5"), "missing": str(d / "missing.json"), "out": d}


def _cases(f) -> dict[str, dict[str, list]]:
    """Per subcommand: the arguments of a missing input, of bad option values and empty ranges
    (exit 2), and of bad data (exit 1: (args, the file the message names))."""
    o = str(f["out"] / "o")
    return {
        "excite": {"usage": [["-o", o + ".h5", "--shape", "zigzag"], ["-o", o + ".h5", "--duration", "-1"],
                             ["-o", o + ".h5", "--shape", "binary", "--f-start", "20", "--f-stop", "20"]],
                   "data": [(["-o", str(f["out"] / "no-such-dir" / "x.h5")], str(f["out"] / "no-such-dir" / "x.h5"))]},
        "record": {"usage": [["-e", f["missing"], "-o", o + ".h5"], ["-e", SWEEP, "-o", o + ".h5", "--trials", "0"],
                             ["-e", SWEEP, "-o", o + ".h5", "--testbed", "no-such-testbed"]],
                   "data": [(["-e", f["garbage_h5"], "-o", o + ".h5"], f["garbage_h5"])]},
        "fit": {"usage": [[f["missing"], "-o", o + ".json"], [LOG, "-o", o + ".json", "--smooth", "0"],
                          [LOG, "-o", o + ".json", "--band", "100", "50"]],
                "data": [([f["garbage_h5"], "-o", o + ".json"], f["garbage_h5"])]},
        "verify": {"usage": [[f["missing"], LOG], [f["model"], LOG, "--lambda", "-1"],
                             [f["model"], LOG, "--band", "80", "40"]],
                   "data": [([f["garbage_json"], LOG], f["garbage_json"])]},
        "export": {"usage": [[f["missing"], "-o", o + ".json"], [f["model"], "-o", o + ".json", "--c-type", "long"],
                             [f["model"], "-o", o + ".json", "--loop-rate", "0"]],
                   "data": [([f["garbage_json"], "-o", o + ".json"], f["garbage_json"])]},
        "testbed": {"usage": [[f["missing"], "-o", o + ".json"], [f["model"], "-o", o + ".json", "--loop", "nowhere"]],
                    "data": [([f["garbage_json"], "-o", o + ".json"], f["garbage_json"])]},
        "run-controller": {"usage": [["--filter", f["missing"], "--lambda", "2"],
                                     ["--wall", "sideways", "--lambda", "2"],
                                     ["--sweep", "5:1:1"], ["--sweep", "1:2:1", "--delay-sweep", "5:1:1"]],
                           "data": [(["--testbed", f["garbage_json"], "--lambda", "2"], f["garbage_json"])]},
    }


def test_every_subcommand_has_its_cases(files):
    assert sorted(_cases(files)) == sorted(COMMANDS)


@pytest.mark.parametrize("command", list(COMMANDS))
def test_usage_errors_exit_2_with_one_error_line(files, command):
    for args in _cases(files)[command]["usage"]:
        res = CliRunner().invoke(cli, [command, *args])
        assert res.exit_code == 2, (args, res.output)
        line = _one_line(res)
        assert line.startswith("Error: "), (args, line)
        if files["missing"] in args:
            assert files["missing"] in line, line
    assert not any(p.name.startswith("o.") for p in files["out"].iterdir())


@pytest.mark.parametrize("command", list(COMMANDS))
def test_bad_data_exit_1_with_one_line_naming_the_file(files, command):
    for args, named in _cases(files)[command]["data"]:
        res = CliRunner().invoke(cli, [command, *args])
        assert res.exit_code == 1, (args, res.output)
        assert _one_line(res).startswith(f"Error: {named}: "), res.stderr


@pytest.mark.parametrize("command", list(COMMANDS))
def test_an_interrupt_exits_130_with_one_line(files, command, monkeypatch):
    """Ctrl-C as the command starts its work (where it checks its outputs)."""
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sysid.io.atomic, "check_outputs", interrupted)
    f, o = files, str(files["out"] / "i")
    args = {"excite": ["-o", o + ".h5"], "record": ["-e", SWEEP, "-o", o + ".h5"], "fit": [LOG, "-o", o + ".json"],
            "verify": [f["model"], LOG], "export": [f["model"], "-o", o + ".json"],
            "testbed": [f["model"], "-o", o + ".json"], "run-controller": ["--lambda", "2"]}[command]
    res = CliRunner().invoke(cli, [command, *args])
    assert res.exit_code == 130, res.output
    assert _one_line(res) == INTERRUPTED


def test_a_usage_error_of_the_group_itself_is_one_line():
    for args in (["no-such-command"], ["--no-such-option"]):
        res = CliRunner().invoke(cli, args)
        assert res.exit_code == 2 and _one_line(res).startswith("Error: "), res.output
