"""The ``teleid`` command group: lazy loading of subcommands and conversion of errors in one place.

Subcommand modules are imported only when that subcommand runs (or when ``--help`` lists them, which
imports no scientific library), so ``teleid --help`` stays instant. Project errors become a one-line
``Error: ...`` on stderr with exit status 1; ``--debug`` shows the traceback instead. Every command
runs inside :func:`sysid.io.atomic.all_or_nothing`: its outputs land together or not at all, and
Ctrl-C ends it with one line and exit status 130 (the shell's convention for SIGINT).
"""

from __future__ import annotations

import importlib

import click

from sysid import __version__

# name -> "module:function"; the modules import numpy/scipy/h5py/matplotlib inside the command.
COMMANDS = {
    "excite": "cli.excite:excite",
    "record": "cli.record:record",
    "fit": "cli.fit:fit",
    "verify": "cli.verify:verify",
    "export": "cli.export:export",
    "run-controller": "cli.run_controller:run_controller",
    "testbed": "cli.testbed:testbed",
}


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text


class LazyGroup(click.Group):
    def parse_args(self, ctx, args):
        from cli.common import ARGV_META_KEY

        ctx.meta[ARGV_META_KEY] = list(args)  # what cli.common.command_line records as provenance
        return super().parse_args(ctx, args)

    def list_commands(self, ctx):
        return sorted(COMMANDS)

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
        from sysid.errors import TeleidError
        from sysid.io.atomic import all_or_nothing

        try:
            # A command's outputs land together when it succeeds, or none of them (sysid.io.atomic). A
            # deliberate exit after the work (verify --min-attenuation failing its check) still lands them.
            deliberate = None
            with all_or_nothing():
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
            click.echo("Interrupted: no output was written.", err=True)
            ctx.exit(130)
        except TeleidError as exc:
            if ctx.params.get("debug"):
                raise
            click.echo(f"Error: {one_line(exc)}", err=True)
            ctx.exit(1)
        except OSError as exc:  # e.g. permission denied or disk full while writing an output
            if ctx.params.get("debug"):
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
