"""``teleid testbed``: a simulated testbed of the user's own device, from its fitted model."""

from __future__ import annotations

from pathlib import Path

import click

from cli.common import TestbedSource, echo_notes, force_constant_option, force_option, verdict_gate

_MAPPING = {
    "full": "master.handle_mass = the fitted handle_mass (handle and hand), user.mass = 0; master_model() is the "
            "fitted full model",
    "reduced": "master.motor_mass = the reduced mass, transmission null (rigid), user.stiffness and user.damping = "
               "the reduced stiffness and damping, user.mass = 0; master_model() is the reduced model",
}


def _unsupported(mf) -> str:
    """What MODEL.json says about its missing full model (``full_verdict``), in a few words."""
    why = mf.raw.get("full_verdict") if isinstance(mf.raw, dict) else None
    if isinstance(why, dict):
        return str(why.get("message") or why.get("reason") or why.get("verdict") or "no reason given")
    return "no reason given"


def _in_newtons(mf, k):
    """The model in the testbed's units: converted by the force constant, or refused naming both units."""
    from sysid.errors import ParameterError
    from sysid.io.units import model_in_newtons, require_loop_units

    if k is not None:
        if mf.units.get("force") == "N":
            raise ParameterError(f"--force-constant converts a model whose force is in A or V; {mf.source} is in N")
        given = mf.units.get("force")
        mf = model_in_newtons(mf, k)
        click.echo(f"note: {mf.source}: the model's force in {given} is taken in N with the force constant "
                   f"{k.text(given)}; its parameters are multiplied by {k.n_per_unit:g}", err=True)
    require_loop_units(mf.units, mf.source, "a testbed")
    return mf


@click.command()
@click.argument("model", type=click.Path(exists=True, dir_okay=False, path_type=Path), metavar="MODEL.json")
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              metavar="TESTBED.json", help="Testbed file to write.")
@click.option("--loop", "loop_path", type=TestbedSource(), default="default", show_default=True,
              metavar="LOOP.json|NAME",
              help="Slave, wall, loop rate and delay (a loop file or a bundled testbed's name).")
@click.option("--name", default=None, metavar="NAME", help="The testbed's name (default: the output file's stem).")
@force_constant_option("The drive's force constant for a model fitted to logs whose force is a current (A) or a "
                       "voltage (V), e.g. '2.5 N/A': its masses, stiffnesses and dampings are multiplied by it, "
                       "into the testbed's kg, N/m and N s/m (a model in other units is refused).")
@click.option("--accept-poor", is_flag=True,
              help="Use a model whose quality.verdict is not 'good' (or that has none), with a warning.")
@click.option("--without-delay", is_flag=True,
              help="Leave the fitted delay out of the device: a latency of the identification's own sensor, "
                   "which the loop's encoder does not have (as export --without-delay).")
@force_option
def testbed(model, output, loop_path, name, force_constant, accept_poor, without_delay, force):
    """Write TESTBED.json: the master and hand of MODEL.json's fitted full model, the loop of LOOP.json.

    `teleid run-controller --testbed TESTBED.json` then simulates the identified device. The masses
    line up with MODEL.json's: master.handle_mass is the fitted handle_mass (handle and hand), with
    user.mass = 0; the fitted delay and drive pole become sensor.latency_s and drive.pole_hz, both
    on the master's motor-force path in the simulation (--without-delay: the pole only). A model
    without a full model (the two-mass structure was not supported) gives a testbed of its reduced
    model: one mass-spring-damper behind its fitted drive chain.
    """
    from cli.common import command_line
    from sysid.io.atomic import check_outputs
    from sysid.io.model_file import load_model
    from sysid.io.provenance import provenance
    from sysid.io.testbed_file import load_loop, write_testbed
    from sysid.teleoperation.device_testbed import simulation_notes, testbed_from_model

    check_outputs([output], force=force)
    mf = _in_newtons(load_model(model), force_constant)
    device, fitted, which = (mf.full, mf.full_chain, "full") if mf.full is not None else \
        (mf.reduced, mf.reduced_chain, "reduced")
    notes = [] if mf.full is not None else [f"{model} holds no full model: the two-mass structure was not supported "
                                            f"({_unsupported(mf)}); the device is simulated as its reduced model, one "
                                            "mass-spring-damper 1/(m s^2 + b s + k) behind its fitted drive chain"]
    warnings = verdict_gate(mf, which, accept_poor=accept_poor, risk="a testbed from it may simulate another device")
    loop = load_loop(loop_path)
    echo_notes(loop.notes)
    chain = fitted.drive(include_delay=not without_delay)
    tb = testbed_from_model(device, loop.testbed, chain=chain, name=name or output.stem)
    warnings += simulation_notes(tb)
    source = {"model": str(model), "loop": str(loop_path), f"{which}_parameters": device.parameters(),
              "mapping": _MAPPING[which], "include_delay": not without_delay,
              "force_constant_n_per_unit": None if force_constant is None else force_constant.n_per_unit,
              "provenance": provenance(command_line(), model=str(model), loop=str(loop_path))}
    write_testbed(output, tb, extra={"source": source}, force=force)
    for text in notes:
        click.echo(f"note: {text}")
    modes = ", ".join(f"{f:.4g} Hz" for f in tb.master_model().resonances_hz())
    click.echo(f"Testbed {tb.name!r} from {model}: master modes {modes}; slave, wall and loop from {loop.source} "
               f"({tb.loop.rate_hz:g} Hz, delay {tb.loop.delay_samples})")
    p = tb.master
    if tb.rigid:
        click.echo(f"  one mass {p.motor_mass:.4g} kg held by {tb.user.stiffness:.4g} N/m, {tb.user.damping:.4g} N s/m")
    else:
        click.echo(f"  motor {p.motor_mass:.4g} kg, handle and hand {p.handle_mass:.4g} kg, transmission "
                   f"{p.transmission_stiffness:.4g} N/m, {p.transmission_damping:.4g} N s/m; hand "
                   f"{tb.user.stiffness:.4g} N/m, {tb.user.damping:.4g} N s/m")
    drive = tb.drive_chain()
    if fitted.delay_s or drive.factors:
        parts = [f"{f.TITLE} {f.shown()[0][1] * (1e3 if f.shown()[0][2] == 's' else 1):.4g} "
                 f"{'ms' if f.shown()[0][2] == 's' else f.shown()[0][2]}" for f in drive.factors]
        left = (f"; the fitted {fitted.delay_s * 1e3:.4g} ms delay left out (--without-delay)"
                if without_delay and fitted.delay_s else "")
        click.echo(f"  drive chain: {', '.join(parts) or 'none'}{left}")
    click.echo(f"Wrote {output}")
    for text in warnings:
        click.echo(f"warning: {text}", err=True)
