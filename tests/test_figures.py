"""Figures that show their content: every figure the commands write, drawn through matplotlib's
renderer, has no legend or text over a bar, a line's labelled data or another label, legend swatches
of the colour drawn, titles that describe what is drawn, and log axes labelled at each decade and,
where there is room, between (tests/figure_checks.py). The demo's figures are checked the same way
in tests/cli/test_demo.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import sysid.plots
from cli.main import cli
from tests.conftest import DATA
from tests.figure_checks import figure_problems


@pytest.fixture
def drawn(monkeypatch):
    """file name -> the figure a command would save (drawn here by the checker, not written: writing
    PNGs is tests/test_plots.py's and the demo test's)."""
    figures = {}

    def recording(fig, path):
        sysid.plots.check_plot_path(path)
        figures[Path(path).name] = fig

    monkeypatch.setattr(sysid.plots, "save", recording)
    return figures


def _run(*args):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


# ------------------------------------------------------------------------------ the checker can fail


def _axes(figsize=(6, 4)):
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots()


def test_the_checker_finds_a_legend_over_data_and_a_text_over_a_bar():
    fig, ax = _axes()
    ax.plot(np.linspace(0, 1, 50), np.linspace(0, 1, 50), label="a line across the whole axes")
    ax.legend(loc="center")
    assert any("legend of axes 0 overlaps the data of line" in p for p in figure_problems(fig))
    fig, ax = _axes()
    ax.bar([0, 1], [5, 3], 0.8, label="bars")
    ax.text(0.6, 2.0, "a long label over the neighbour", ha="center")
    assert any("overlaps bar" in p for p in figure_problems(fig))


def test_the_checker_finds_overlapping_shades_and_a_swatch_of_another_colour():
    fig, ax = _axes()
    ax.plot([1, 2], [1, 2], label="data")
    ax.axvspan(1.0, 1.8, color="tab:cyan", alpha=0.12, label="wide band")
    ax.axvspan(1.5, 1.9, color="tab:olive", alpha=0.12, label="narrow band")
    sysid.plots._beside(ax)
    problems = figure_problems(fig)
    assert any("translucent 'wide band' overlaps 'narrow band'" in p for p in problems), problems


def test_the_checker_finds_a_log_axis_labelled_only_at_decades():
    fig, ax = _axes()
    ax.plot([0, 20], [1.0, 25.0], label="limit")
    ax.set_yscale("log")
    ax.yaxis.set_minor_formatter(__import__("matplotlib").ticker.NullFormatter())
    problems = figure_problems(fig)
    assert any("room but no label between 1 and 10" in p for p in problems), problems
    fig, ax = _axes()
    ax.plot([0, 20], [1.0, 25.0], label="limit")
    ax.set_yscale("log")
    sysid.plots._plain_log_ticks(ax, "y")
    sysid.plots._beside(ax)
    assert figure_problems(fig) == []  # 1, 2, 5, 10, 20


# ------------------------------------------------------------------------------ the commands' figures


def test_the_pipelines_figures_show_their_content(tmp_path, drawn, paper_model, paper_filter):
    t = tmp_path
    _run("excite", "-o", t / "s.h5", "--duration", "1", "--plot", t / "excitation.png")
    _run("record", "-e", t / "s.h5", "-o", t / "l.h5", "--plot", t / "fig9.png", "--trials", "1")
    _run("fit", DATA / "paper-testbed.h5", "-o", t / "m.json", "--plot", t / "fig10.png")
    _run("verify", paper_model, DATA / "paper-testbed.h5", "--plot", t / "fig11.png")
    _run("verify", paper_model, DATA / "paper-testbed.h5", "--loop", "default", "--plot", t / "fig11-loop.png")
    _run("run-controller", "--filter", paper_filter, "--compensators", "standard,cancellation", "--no-price",
         "--plot", t / "fig12.png")
    _run("run-controller", "--compensators", "standard", "--lambda", "3", "--duration", "0.5", "--no-price",
         "--plot", t / "fig12-standard.png")
    assert sorted(drawn) == sorted(["excitation.png", "fig9.png", "fig10.png", "fig11.png", "fig11-loop.png",
                                    "fig12.png", "fig12-standard.png"])
    for name, fig in drawn.items():
        assert figure_problems(fig) == [], name
    titles = {name: " ".join(a.get_title(loc="left") for a in fig.axes) for name, fig in drawn.items()}
    assert "with and without cancellation" in titles["fig12.png"]
    assert "with and without cancellation" not in titles["fig12-standard.png"]
    assert "(a) Slave at hard contact, standard (paper Fig. 12)" in titles["fig12-standard.png"]


@pytest.mark.slow
def test_a_sweeps_figure_shows_its_content(tmp_path, drawn):
    """A sweep with the price (transparency panel) and a delay sweep: one stabiliser that stays stable
    to the sweep's top (its "+" and "stable to the sweep's end"), one that fails."""
    _run("run-controller", "--compensators", "standard,cancellation+passivity", "--sweep", "3:9:3",
         "--delay-sweep", "0:5:5", "--plot", tmp_path / "sweep.png")
    fig = drawn["sweep.png"]
    assert len(fig.axes) == 3 and figure_problems(fig) == []
    ticks = " | ".join(" ".join(t.get_text().split()) for t in fig.axes[0].get_xticklabels())
    assert "stable to the sweep's end (9)" in ticks and "fails at λ" in ticks, ticks


@pytest.mark.slow
def test_emps_fit_figure_keeps_its_legend_off_the_data(realdata, tmp_path, drawn):
    """On EMPS the legend used to cover the 1-sigma band (matplotlib's 'best' place had none free)."""
    _run("fit", realdata / "emps" / "DATA_EMPS.mat", "--input-column", "vir*gtau", "--output-column", "qm",
         "-o", tmp_path / "m.json", "--plot", tmp_path / "fig10.png")
    assert figure_problems(drawn["fig10.png"]) == []
