"""Pieces shared by the commands: the --force, --plot and log-column options, the recording's warnings
and the command line for provenance."""

from __future__ import annotations

import functools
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


def column_options(func):
    """``--input-column`` and ``--output-column`` (stored as ``input_name``, ``output_name``).

    The old names ``--input`` and ``--output`` still work, hidden, as aliases; giving both names
    of one option with different values is a usage error.
    """

    @functools.wraps(func)
    def command(*args, input_alias=None, output_alias=None, **kwargs):
        for name, new, old, value in (("input_name", "--input-column", "--input", input_alias),
                                      ("output_name", "--output-column", "--output", output_alias)):
            if value is None:
                continue
            if kwargs.get(name) not in (None, value):
                raise click.UsageError(f"{old} is the old name of {new}; give one of them")
            kwargs[name] = value
        return func(*args, **kwargs)

    for option in reversed((
        click.option("--input-column", "input_name", default=None, metavar="NAME",
                     help="Force column/variable of CSV or MATLAB logs (a*b: a product of MATLAB variables; "
                          "default: the one named force, input or u)."),
        click.option("--output-column", "output_name", default=None, metavar="NAME",
                     help="Output column/variable of CSV or MATLAB logs (default: the one named position, velocity, "
                          "acceleration, output or y)."),
        click.option("--input", "input_alias", default=None, hidden=True),
        click.option("--output", "output_alias", default=None, hidden=True),
    )):
        command = option(command)
    return command


def echo_warnings(recording) -> None:
    """Each of the recording's warnings as ``warning: <text>`` on stderr."""
    for text in recording.warnings:
        click.echo(f"warning: {text}", err=True)
