"""Pieces shared by the commands: the --force, --plot and log-column options, the --accept-poor gate,
the recording's warnings and the command line for provenance."""

from __future__ import annotations

import contextlib
import functools
import os
import shlex
import sys
import threading
import time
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


def check_band_option(ctx, param, value):
    """The callback of a ``LO HI`` band option [Hz]: positive and not empty, checked while the command
    line is parsed (a usage error, exit status 2); the upper edge is checked against the logs'
    Nyquist frequency once they are read (:func:`check_band_nyquist`)."""
    if value is None:
        return None
    from sysid.checks import check_band
    from sysid.errors import ParameterError

    try:
        return check_band(value, float("inf"), param.opts[0])
    except ParameterError as exc:
        raise click.UsageError(str(exc), ctx=ctx) from None


def check_band_nyquist(band_hz, fs_hz: float, option: str):
    """``band_hz`` (None passes) below the Nyquist frequency of logs sampled at ``fs_hz``, else a
    ParameterError naming the option (a usage error)."""
    if band_hz is None:
        return None
    from sysid.checks import check_band

    return check_band(band_hz, fs_hz, option)


def verdict_gate(model, section: str, *, accept_poor: bool, risk: str) -> list[str]:
    """The ``--accept-poor`` gate: refuse a model whose ``quality.verdict`` is not ``good``.

    Parameters
    ----------
    model : sysid.io.model_file.ModelFile
    section : {"full", "reduced"}
        The model the command uses.
    accept_poor : bool
        ``--accept-poor`` was given: use the model anyway, with a warning.
    risk : str
        What a model that is not good may do in this command, e.g. "a filter from it may cancel the
        wrong motion".

    Returns
    -------
    list of str
        Nothing for a good model; with ``accept_poor``, the warning to print.

    Raises
    ------
    InputError
        The verdict is not good (or the section has none) and ``accept_poor`` is False; the message
        names the file, the verdict and its reason, and the option.
    """
    from sysid.errors import InputError

    verdict = {"full": model.full_verdict, "reduced": model.reduced_verdict}[section]
    if verdict == "good":
        return []
    reason = {"full": model.full_quality, "reduced": model.reduced_quality}[section].get("reason")
    why = ("has no quality.verdict" if verdict is None
           else f"has quality.verdict {verdict!r}{f' ({reason})' if reason else ''}")
    if not accept_poor:
        raise InputError(f"{model.source}: the {section} model {why}; {risk}. Fix the identification, or use it "
                         "anyway with --accept-poor")
    return [f"{model.source}: the {section} model {why}; used because of --accept-poor"]


# sysid.testbed.BUNDLED_TESTBEDS's names, spelt out so `--help` imports no numpy (a test checks they agree).
BUNDLED_TESTBED_NAMES = ("default", "backlash", "realistic")


# sysid.coupled_testbed.BUNDLED_COUPLED_TESTBEDS's names, the N-axis testbeds (a test checks they agree).
BUNDLED_AXES_TESTBED_NAMES = ("3-axis", "3-axis-strong")


class TestbedSource(click.ParamType):
    """A testbed or loop file that exists, or the name of a bundled testbed (:data:`BUNDLED_TESTBED_NAMES`,
    and the N-axis :data:`BUNDLED_AXES_TESTBED_NAMES`, which the commands that take one-axis testbeds refuse).

    The value is a :class:`pathlib.Path` for a file, a str for a name (an existing file of that name
    wins); anything else is a usage error (exit status 2).
    """

    name = "testbed"

    def convert(self, value, param, ctx):
        if isinstance(value, Path) or Path(value).is_file():
            return Path(value)
        if value in BUNDLED_TESTBED_NAMES or value in BUNDLED_AXES_TESTBED_NAMES:
            return str(value)
        names = ", ".join(BUNDLED_TESTBED_NAMES + BUNDLED_AXES_TESTBED_NAMES)
        self.fail(f"{value!r} is neither an existing file nor a bundled testbed ({names})", param, ctx)


ARGV_META_KEY = "teleid.argv"


def command_line() -> str:
    """The command as invoked, for provenance attributes: ``teleid`` and the arguments the command
    group parsed (stored by :mod:`cli.main` in ``ctx.meta``), so a command run from Python (``make
    demo``, click's test runner) records its own arguments; outside a click command, ``sys.argv``."""
    ctx = click.get_current_context(silent=True)
    argv = None if ctx is None else ctx.meta.get(ARGV_META_KEY)
    args = list(sys.argv[1:]) if argv is None else list(argv)
    return " ".join(shlex.quote(a) for a in ["teleid", *args])


# Units a foreign log's output and input may be in: V for a voltage measured instead of a position
# (e.g. an electronic circuit), V or A for a drive voltage or a motor current instead of a force.
LOG_POSITION_UNITS = ("m", "rad", "V")
LOG_FORCE_UNITS = ("N", "N m", "V", "A")


class ForceConstantType(click.ParamType):
    """A drive's force constant, ``2.5`` or ``2.5 N/A`` (``N/V``): newtons per unit of a force in A or
    V (:func:`sysid.io.units.parse_force_constant`); anything else is a usage error."""

    name = "force constant"

    def convert(self, value, param, ctx):
        from sysid.errors import ParameterError
        from sysid.io.units import ForceConstant, parse_force_constant

        if isinstance(value, ForceConstant):
            return value
        try:
            return parse_force_constant(value)
        except ParameterError as exc:
            self.fail(str(exc), param, ctx)


def force_constant_option(help_text: str):
    """``--force-constant K`` (stored as ``force_constant``, default None) of type :class:`ForceConstantType`."""
    return click.option("--force-constant", "force_constant", type=ForceConstantType(), default=None,
                        metavar="N/A|N/V", help=help_text)


def log_options(func):
    """The options that say how to read foreign logs (CSV, MATLAB), shared by every command that
    reads logs: ``--input-column``, ``--output-column``, ``--output-kind``, ``--position-unit``,
    ``--force-unit``, ``--rate``, ``--force-limit`` and ``--force-constant``. The command receives
    them as one dict ``log_read`` of :func:`sysid.io.logs.read_log`'s keyword arguments and
    ``force_constant`` (:func:`read_logs` applies it)."""

    @functools.wraps(func)
    def command(*args, input_name, output_name, output_kind, position_unit, force_unit, rate_hz, force_limit,
                force_constant, **kwargs):
        kwargs["log_read"] = {"input_name": input_name, "output_name": output_name, "output_kind": output_kind,
                              "rate_hz": rate_hz, "position_unit": position_unit, "force_unit": force_unit,
                              "force_limit": force_limit, "force_constant": force_constant}
        return func(*args, **kwargs)

    for option in reversed((
        click.option("--input-column", "input_name", default=None, metavar="NAME",
                     help="Force column/variable of CSV or MATLAB logs (a*b: a product of MATLAB variables; "
                          "default: the one named force, input or u)."),
        click.option("--output-column", "output_name", default=None, metavar="NAME",
                     help="Output column/variable of CSV or MATLAB logs (default: the one named position, velocity, "
                          "acceleration, output or y)."),
        click.option("--output-kind", type=click.Choice(["position", "velocity", "acceleration"]), default=None,
                     help="What the output measures (converted to position in the frequency domain)."),
        click.option("--position-unit", type=click.Choice(LOG_POSITION_UNITS), default=None,
                     help="Unit of the output of CSV or MATLAB logs (default m; HDF5 logs declare theirs)."),
        click.option("--force-unit", type=click.Choice(LOG_FORCE_UNITS), default=None,
                     help="Unit of the input of CSV or MATLAB logs (default N; HDF5 logs declare theirs)."),
        click.option("--rate", "rate_hz", type=click.FloatRange(min=0, min_open=True), default=None, metavar="HZ",
                     help="Sample rate [Hz] of logs without a time column; overrides one that is there."),
        click.option("--force-limit", type=click.FloatRange(min=0, min_open=True), default=None, metavar="F",
                     help="The drive's force limit, in the log's force unit: a log that exceeds it is refused, a "
                          "flat top below it is accepted with a warning."),
        force_constant_option("The drive's force constant for logs whose force is a current (A) or a voltage (V), "
                              "e.g. '2.5 N/A': the force is taken as K times the logged value, in N."),
    )):
        command = option(command)
    return command


def read_logs(paths, log_read: dict):
    """:func:`sysid.io.logs.read_log` with the options of :func:`log_options`; the reader's warnings
    are printed, one ``warning: <text>`` line each, on stderr. With ``--force-constant`` a force in A
    or V becomes N (:func:`sysid.io.units.recording_in_newtons`), and a note says so; a log already
    in N keeps its force (the constant may convert a model or a filter instead)."""
    from sysid.io.logs import read_log

    options = {k: v for k, v in log_read.items() if k != "force_constant"}
    recording = read_log(list(paths), **options)
    echo_warnings(recording)
    k = log_read.get("force_constant")
    if k is not None and recording.force_unit != "N":
        from sysid.io.units import recording_in_newtons

        unit = recording.force_unit
        recording = recording_in_newtons(recording, k)
        echo_notes([f"the logs' force in {unit} is taken in N with the force constant {k.text(unit)}"])
    return recording


def echo_warnings(recording) -> None:
    """Each of the recording's warnings as ``warning: <text>`` on stderr."""
    for text in recording.warnings:
        click.echo(f"warning: {text}", err=True)


def _progress_shown(stream) -> bool:
    """Progress is shown on a terminal, or anywhere when the environment sets ``TELEID_PROGRESS=1``."""
    return os.environ.get("TELEID_PROGRESS") == "1" or (hasattr(stream, "isatty") and stream.isatty())


def progress_bar(length: int, label: str):
    """A :func:`click.progressbar` of ``length`` steps on stderr (never stdout: results may be piped),
    shown under :func:`working`'s rule. On stderr that is not a terminal (``TELEID_PROGRESS=1``),
    click prints only the label, once."""
    stream = sys.stderr
    return click.progressbar(length=length, label=label, file=stream, hidden=not _progress_shown(stream))


@contextlib.contextmanager
def working(label: str, *, delay_s: float = 1.0, interval_s: float = 0.2):
    """A spinner on stderr while a step that may take seconds runs: ``| label 3.4 s``.

    It appears only after ``delay_s`` (short steps stay quiet) and only when stderr is a terminal,
    or when the environment sets ``TELEID_PROGRESS=1``; the line is cleared when the step ends.
    """
    stream = sys.stderr
    if not _progress_shown(stream):
        yield
        return
    done = threading.Event()
    start = time.perf_counter()
    shown = [False]

    def spin():
        frames = "|/-\\"
        i = 0
        if done.wait(delay_s):
            return
        while not done.is_set():
            shown[0] = True
            stream.write(f"\r{frames[i % 4]} {label} {time.perf_counter() - start:.1f} s")
            stream.flush()
            i += 1
            done.wait(interval_s)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
        if shown[0]:
            stream.write("\r" + " " * (len(label) + 16) + "\r")
            stream.flush()


def echo_notes(notes) -> None:
    """Each note (something ignored on purpose, e.g. a loop file's master) as ``note: <text>`` on stderr."""
    for text in notes:
        click.echo(f"note: {text}", err=True)
