"""Pieces shared by the commands: the --force option and the command line for provenance."""

from __future__ import annotations

import shlex
import sys

import click

force_option = click.option("--force", is_flag=True, help="Overwrite output files that exist.")


def command_line() -> str:
    """The command as typed, for provenance attributes."""
    return " ".join(shlex.quote(a) for a in ["teleid", *sys.argv[1:]])
