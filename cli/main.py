"""The ``teleid`` command group: lazy loading of subcommands and conversion of errors in one place.

Subcommand modules are imported only when that subcommand runs (or when ``--help`` lists them, which
imports no scientific library), so ``teleid --help`` stays instant. The error contract, one line on
stderr each (``--debug`` shows the traceback instead):

* exit status 2, ``Error: <message>``: a usage error, the command line asks for what cannot be done
  as asked: an unknown or missing option, a bad option value or an empty range
  (:class:`~sysid.errors.ParameterError`), an input file that does not exist;
* exit status 1, ``Error: <file>: <problem>``: the files do not allow the work: bad data in an
  input (:class:`~sysid.errors.InputError`), a fit the data cannot carry, an output that exists
  (without ``--force``), a write that fails;
* exit status 130, ``Interrupted: no output was written.``: Ctrl-C (SIGINT) before the outputs
  landed. Every command runs inside :func:`sysid.io.atomic.all_or_nothing`: its outputs land
  together or not at all; from the moment they landed SIGINT is ignored, so a command interrupted
  after that exits 0 with every output complete.
"""

from __future__ import annotations

import errno
import importlib
import sys

import click

from sysid import __version__

# name -> "module:function", in the pipeline's order (the order `teleid --help` lists them); the
# modules import numpy/scipy/h5py/matplotlib inside the command.
COMMANDS = {
    "excite": "cli.excite:excite",
    "record": "cli.record:record",
    "fit": "cli.fit:fit",
    "verify": "cli.verify:verify",
    "export": "cli.export:export",
    "testbed": "cli.testbed:testbed",
    "run-controller": "cli.run_controller:run_controller",
}

INTERRUPTED = "Interrupted: no output was written."


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text


class LazyGroup(click.Group):
    """The command group: subcommands imported when used, every error one line (module docstring)."""

    _landing = None  # the running command's sysid.io.atomic.Landing
    _as_program = False  # called as the program (cli()): the process ends when main returns

    def __call__(self, *args, **kwargs):
        """``cli()``, the program's entry: SIGINT stays ignored from the moment the outputs landed
        to the process's exit (its interpreter's shutdown included), where ``cli.main(...)`` called
        as a function (click's test runner) restores the handler when it returns."""
        self._as_program = True
        try:
            return self.main(*args, **kwargs)
        finally:
            self._as_program = False

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        """click's ``main`` with the module docstring's error contract in standalone mode (click's
        own handling, which prints the usage block before a usage error, is left to callers that
        pass ``standalone_mode=False``)."""
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        debug = "--debug" in (sys.argv[1:] if args is None else list(args))
        code = 0
        self._landing = None
        try:
            try:
                rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
                code = rv if isinstance(rv, int) and not isinstance(rv, bool) else 0
            except click.exceptions.NoArgsIsHelpError as exc:
                exc.show()
                code = exc.exit_code
            except click.ClickException as exc:
                if debug:
                    raise
                click.echo(f"Error: {one_line(exc.format_message())}", err=True)
                code = exc.exit_code
            except click.Abort:  # Ctrl-C outside a command's own handling (while parsing, say)
                code = self._interrupted()
            except KeyboardInterrupt:
                code = self._interrupted()
            sys.exit(code)
        except KeyboardInterrupt:  # arriving while the message above is printed: the code stands
            sys.exit(code or self._interrupted(quiet=True))
        finally:
            if self._landing is not None and not self._as_program:
                self._landing.release()

    def _interrupted(self, *, quiet: bool = False) -> int:
        """Exit status of a Ctrl-C: 0 once the outputs have landed, else 130 with the message."""
        if self._landing is not None and self._landing.landed:
            return 0
        if not quiet:
            click.echo(INTERRUPTED, err=True)
        return 130

    def parse_args(self, ctx, args):
        from cli.common import ARGV_META_KEY

        ctx.meta[ARGV_META_KEY] = list(args)  # what cli.common.command_line records as provenance
        return super().parse_args(ctx, args)

    def list_commands(self, ctx):
        return list(COMMANDS)

    def get_command(self, ctx, name):
        target = COMMANDS.get(name)
        if target is None:
            return None
        module_name, attr = target.split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                return None  # command not built yet
            raise
        return getattr(module, attr)

    def invoke(self, ctx):
        from sysid.errors import OutputExistsError, ParameterError, TeleidError
        from sysid.io.atomic import all_or_nothing

        try:
            # A command's outputs land together when it succeeds, or none of them (sysid.io.atomic). A
            # deliberate exit after the work (verify --min-attenuation failing its check) still lands them.
            deliberate = None
            with all_or_nothing(hold_sigint=True) as landing:
                self._landing = landing
                try:
                    result = super().invoke(ctx)
                except click.exceptions.Exit as exc:
                    deliberate = exc
            if deliberate is not None:
                raise deliberate
            return result
        except KeyboardInterrupt:
            if ctx.params.get("debug"):
                raise
            ctx.exit(self._interrupted())
        except (click.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except TeleidError as exc:
            if ctx.params.get("debug"):
                raise
            click.echo(f"Error: {one_line(exc)}", err=True)
            # A value outside its range is the command line's fault (usage, 2); an output that exists
            # and bad data are the files' (1).
            ctx.exit(2 if isinstance(exc, ParameterError) and not isinstance(exc, OutputExistsError) else 1)
        except OSError as exc:  # e.g. permission denied or disk full while writing an output
            if ctx.params.get("debug") or exc.errno == errno.EPIPE:  # a closed pipe: click ends quietly
                raise
            name = getattr(exc, "filename", None)
            where = f"{name}: " if name else ""
            click.echo(f"Error: {where}{exc.strerror or one_line(exc)}", err=True)
            ctx.exit(1)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="teleid")
@click.option("--debug", is_flag=True, help="Show the full traceback of an error.")
@click.pass_context
def cli(ctx, debug):
    """Identify a haptic master and cancel the motion its force feedback induces.

    Pipeline: excite -> (play on the device, or record on the simulated testbed) -> fit -> verify
    -> export -> run-controller.
    """
    ctx.obj = {"debug": debug}


def main():  # pragma: no cover - console entry point
    cli()


if __name__ == "__main__":  # pragma: no cover
    cli()
