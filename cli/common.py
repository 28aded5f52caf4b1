"""Pieces shared by the commands: the --force and --plot options and the command line for provenance."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import click

force_option = click.option("--force", is_flag=True, help="Overwrite output files that exist.")


class PlotPath(click.Path):
    """A figure file to write: ``.png``, ``.pdf`` or ``.svg`` (any case), the format its extension names.

    Any other extension is a usage error (exit status 2) while the command line is parsed, before
    any work is done. The value is a :class:`pathlib.Path`.
    """

    name = "plot file"

    def __init__(self) -> None:
        super().__init__(dir_okay=False, path_type=Path)

    def convert(self, value, param, ctx):
        from sysid.errors import ParameterError
        from sysid.plots import check_plot_path

        path = super().convert(value, param, ctx)
        try:
            check_plot_path(path)
        except ParameterError as exc:
            self.fail(str(exc), param, ctx)
        return path


def plot_option(help_text: str):
    """``--plot FIG`` (stored as ``plot_path``, default None) of type :class:`PlotPath`."""
    return click.option("--plot", "plot_path", type=PlotPath(), default=None, metavar="FIG.png|.pdf|.svg",
                        help=help_text)


def command_line() -> str:
    """The command as typed, for provenance attributes."""
    return " ".join(shlex.quote(a) for a in ["teleid", *sys.argv[1:]])
