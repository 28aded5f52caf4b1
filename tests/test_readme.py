"""The README is generated from the code where it can drift from it: its synopses from click's own
parameters, its pipeline table from the demo's commands, its results tables and timings from the
demo's report and measured runs (tools/readme.py and its recorded inputs). It fails when README.md
differs from what the script would write, and checks the rest of the interface the README promises:
every option has help text, ``-o/--output`` is every command's main output, the help lists the
commands in pipeline order, and the quick start is ``make demo`` and ``make test``."""

from __future__ import annotations

import re

import click
import pytest
from click.testing import CliRunner

from cli.main import COMMANDS, cli
from tests.conftest import ROOT
from tools import readme


def test_the_readme_is_what_tools_readme_writes():
    text = (ROOT / "README.md").read_text()
    inputs = readme.load_inputs()
    assert "demo" in inputs, "tools/readme-inputs.json holds no demo report: run python tools/readme.py measure"
    assert text == readme.render(text, inputs), "README.md is stale: run python tools/readme.py update"
    keys = set(re.findall(r"<!-- generated: ([^>]+?) -->", text))
    assert keys == set(readme.sections(inputs)), keys ^ set(readme.sections(inputs))


def test_a_changed_option_makes_the_readme_stale(monkeypatch):
    """The check can fail: a synopsis follows the command's parameters."""
    text = (ROOT / "README.md").read_text()
    cmd = cli.get_command(click.Context(cli), "fit")
    monkeypatch.setattr(cmd, "params", [p for p in cmd.params if p.name != "smooth"])
    assert readme.render(text, readme.load_inputs()) != text


def test_the_quick_start_is_two_commands():
    text = (ROOT / "README.md").read_text()
    quick = text.split("## Quick start", 1)[1].split("```", 2)[1]
    assert quick.strip().splitlines() == ["make demo", "make test"]


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_option_has_help_and_o_is_the_main_output(name):
    cmd = cli.get_command(click.Context(cli), name)
    missing = [p.opts for p in cmd.params if isinstance(p, click.Option) and not p.hidden and not p.help]
    assert not missing, f"{name}: options without help text: {missing}"
    (out,) = [p for p in cmd.params if isinstance(p, click.Option) and "-o" in p.opts]
    assert "--output" in out.opts
    json_options = [p for p in cmd.params if isinstance(p, click.Option) and "--json" in p.opts]
    if json_options:  # where a command writes a report, it is its main output: -o and --json name one file
        (report,) = json_options
        assert report.metavar == out.metavar, (report.metavar, out.metavar)


def test_the_help_lists_the_commands_in_pipeline_order():
    text = CliRunner().invoke(cli, ["--help"]).output
    listed = [line.split()[0] for line in text.split("Commands:")[1].strip().splitlines()]
    assert listed == ["excite", "record", "fit", "verify", "export", "testbed", "run-controller"]
