"""sysid.plots: files in the format their extension names, readable phase on noisy records, labelled
figures (units, legends, panels), unsupported models named but not drawn, plain log tick labels."""

import ast

import click
import pytest
from click.testing import CliRunner

from cli.common import plot_option
from sysid import plots
from sysid.errors import ParameterError
from tests.conftest import ROOT

MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF"}


def _legend_texts(ax) -> list[str]:
    legend = ax.get_legend()
    assert legend is not None, f"axes {ax.get_title()!r} has no legend"
    return [t.get_text() for t in legend.get_texts()]


def _all_legend_text(fig) -> str:
    return " | ".join(t for ax in fig.axes if ax.get_legend() for t in _legend_texts(ax))


def _line(ax, prefix: str):
    (line,) = [ln for ln in ax.get_lines() if ln.get_label().startswith(prefix)]
    return line


def _tick_texts(fig) -> list[str]:
    fig.canvas.draw()
    out = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for minor in (False, True):
                out += [t.get_text() for t in axis.get_ticklabels(minor=minor) if t.get_text()]
    return out


def _tiny_figure():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    fig.subplots().plot([0, 1], [1, 0])
    return fig


# ----------------------------------------------------------------------------------------- saving


@pytest.mark.parametrize("name", ["f.png", "f.pdf", "f.svg", "f.PNG", "f.Pdf", "f.SVG"])
def test_save_writes_the_format_the_extension_names(tmp_path, name):
    path = tmp_path / name
    plots.save(_tiny_figure(), path)
    data = path.read_bytes()
    fmt = name.rsplit(".", 1)[1].lower()
    if fmt == "svg":
        assert b"<svg" in data[:2000] and not data.startswith(MAGIC["png"])
    else:
        assert data.startswith(MAGIC[fmt]), data[:8]


def test_save_replaces_an_existing_file_whole(tmp_path):
    path = tmp_path / "f.pdf"
    path.write_bytes(b"old content")
    plots.save(_tiny_figure(), path)
    assert path.read_bytes().startswith(b"%PDF")


@pytest.mark.parametrize("name", ["f.jpg", "f.eps", "f.png.txt", "f"])
def test_unknown_extension_is_refused_before_writing(tmp_path, name):
    path = tmp_path / name
    with pytest.raises(ParameterError) as info:
        plots.save(_tiny_figure(), path)
    msg = str(info.value)
    assert all(ext in msg for ext in (".png", ".pdf", ".svg"))
    assert (path.suffix in msg) if path.suffix else ("no extension" in msg)
    assert not path.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(ParameterError):
        plots.check_plot_path(path)


def test_check_plot_path_returns_the_format():
    assert [plots.check_plot_path(p) for p in ("a.png", "b.PDF", "dir.x/c.Svg")] == ["png", "pdf", "svg"]


def test_plot_option_makes_an_unknown_extension_a_usage_error_before_any_work():
    ran = []

    @click.command()
    @plot_option("A figure.")
    def cmd(plot_path):
        ran.append(plot_path)

    bad = CliRunner().invoke(cmd, ["--plot", "fig.jpg"])
    assert bad.exit_code == 2, bad.output
    assert "fig.jpg" in bad.output and ".png, .pdf, .svg" in bad.output
    assert ran == []
    ok = CliRunner().invoke(cmd, ["--plot", "fig.SVG"])
    assert ok.exit_code == 0, ok.output
    assert ran and ran[0].name == "fig.SVG"


def test_only_sysid_plots_imports_matplotlib_and_only_inside_functions():
    for path in sorted((ROOT / "sysid").rglob("*.py")) + sorted((ROOT / "cli").glob("*.py")):
        tree = ast.parse(path.read_text())
        top = set(tree.body)
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                if any(n.split(".")[0] == "matplotlib" for n in names):
                    assert path.name == "plots.py" and path.parent.name == "sysid", path
                    assert node not in top, f"{path.name}:{node.lineno} imports matplotlib at module level"
