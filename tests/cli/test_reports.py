"""Every report is printed whatever the output options: a command given ``--json``, ``--plot`` (or
fit's ``--etfe-out``) prints what it prints without them, apart from the lines naming the files it
wrote; those options only add files."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

from cli.main import cli
from tests.conftest import DATA

LOG = str(DATA / "paper-testbed.h5")

# A line naming written files, the only thing an output option may add or change (what follows
# the names, e.g. excite's description of the design, is report).
WROTE = re.compile(r"^(?:wrote|Wrote|results:|plot:|trace:) [^:]*(?:: (.*))?$")


def _report(args) -> list[str]:
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    out = []
    for line in res.stdout.splitlines():
        m = WROTE.match(line)
        if m is None:
            out.append(line)
        elif m.group(1):
            out.append(m.group(1))
    return out


def _same_report(plain, with_files, written):
    """The report of ``plain`` equals that of ``with_files``, which wrote every file of ``written``."""
    bare = _report(plain)
    assert bare, "the command printed no report"
    assert _report(with_files) == bare
    assert all(p.exists() for p in written)


@pytest.mark.parametrize("command", ["excite", "record", "run-controller-sweep",
                                     pytest.param("verify", marks=pytest.mark.slow),
                                     pytest.param("run-controller-runs", marks=pytest.mark.slow)])
def test_output_options_only_add_files(tmp_path, paper_model, command):
    t = tmp_path
    if command == "excite":
        base, extra = ["excite", "--duration", "0.5"], ["--csv", str(t / "s.csv"), "--plot", str(t / "s.png")]
        written = [t / "s.csv", t / "s.png"]
        plain, full = [*base, "-o", str(t / "a.h5")], [*base, "-o", str(t / "b.h5"), *extra]
    elif command == "record":
        plain = ["record", "-e", str(DATA / "paper-sweep.h5"), "-o", str(t / "a.h5"), "--trials", "1"]
        full = ["record", "-e", str(DATA / "paper-sweep.h5"), "-o", str(t / "b.h5"), "--trials", "1",
                "--plot", str(t / "r.png")]
        written = [t / "r.png"]
    elif command == "verify":
        plain = ["verify", str(paper_model), LOG, "--loop", "default"]
        full = [*plain, "--json", str(t / "v.json"), "--plot", str(t / "v.png")]
        written = [t / "v.json", t / "v.png"]
    elif command == "run-controller-sweep":
        # a sweep's price at contact is part of its report, with or without --json and --plot
        plain = ["run-controller", "--compensators", "standard", "--sweep", "4:4:1"]
        full = [*plain, "--json", str(t / "s.json"), "--plot", str(t / "s.png")]
        written = [t / "s.json", t / "s.png"]
    else:
        plain = ["run-controller", "--compensators", "standard", "--lambda", "3", "--duration", "0.3"]
        full = [*plain, "--json", str(t / "r.json"), "--plot", str(t / "r.png"), "--trace", str(t / "r.h5")]
        written = [t / "r.json", t / "r.png", t / "r.h5"]
    _same_report(plain, full, written)
    if command.startswith("run-controller"):
        assert "the price at contact" in "\n".join(_report(plain))


@pytest.mark.slow
def test_fit_prints_the_same_summary_with_etfe_out_and_plot(tmp_path):
    t = tmp_path
    _same_report(["fit", LOG, "-o", str(t / "a.json")],
                 ["fit", LOG, "-o", str(t / "b.json"), "--etfe-out", str(t / "e.h5"), "--plot", str(t / "f.png")],
                 [t / "e.h5", t / "f.png"])
