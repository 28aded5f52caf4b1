"""``teleid export``: discretise the cancellation model for the servo loop (paper Sec. 6)."""

from __future__ import annotations

from pathlib import Path

import click

from cli.common import force_option

DEFAULT_RATE_HZ = 5000.0


@click.command()
@click.argument("model", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="FILTER.json to write.")
@click.option("--rate", "rate_hz", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Loop rate [Hz] (default: the model's loop.rate_hz, else 5000).")
@click.option("--prewarp-hz", "prewarp_hz", type=float, default=None,
              help="Prewarp the Tustin map at this frequency [Hz] (below Nyquist).")
@click.option("--c-header", "c_header_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write a self-contained C99 header implementing the filter.")
@force_option
def export(model, output, rate_hz, prewarp_hz, c_header_path, force):
    """Write the Tustin-discretised cancellation filter of MODEL.json (and optionally a C header).

    The filter maps the applied motor force [N] to the predicted induced motor position [m]
    (lfilter convention, a[0] = 1; other units if the model's log had them, named in the file's
    input and output); subtract its output from the measured position before commanding the slave
    (Eq. 5).
    """
    import json

    from cli.common import command_line
    from sysid.cancellation.filter_design import discretize_reduced
    from sysid.errors import InputError
    from sysid.io.atomic import check_outputs
    from sysid.io.c_header import c_header, write_c_header
    from sysid.io.filter_file import filter_from_dict, write_filter
    from sysid.io.model_file import load_model
    from sysid.io.provenance import provenance

    check_outputs([output, c_header_path], force=force)
    mf = load_model(model)
    if mf.reduced is None:
        raise InputError(f"{model}: holds no reduced model (section 'reduced' is null); refit with --model reduced or both")
    if rate_hz is None:
        rate_hz = mf.loop.rate_hz if mf.loop is not None else DEFAULT_RATE_HZ
    tf = discretize_reduced(mf.reduced, rate_hz, prewarp_hz=prewarp_hz)
    if mf.tuned_for_loop and mf.tuned_prewarp_hz != tf.prewarp_hz:
        click.echo(f"warning: {model} was tuned (fit --loop) for a Tustin filter {_prewarp(mf.tuned_prewarp_hz)}; "
                   f"this one is {_prewarp(tf.prewarp_hz)}, a filter whose stability the tuning did not check "
                   f"(export with {_prewarp_option(mf.tuned_prewarp_hz)})", err=True)
    prov = provenance(
        command_line(),
        model=str(model),
        model_created=(mf.raw.get("provenance") or {}).get("created") if isinstance(mf.raw.get("provenance"), dict) else None,
        rate_hz=float(rate_hz),
        prewarp_hz=prewarp_hz,
    )
    u = mf.units
    written = write_filter(output, tf, provenance=prov, force=force, position_unit=u["position"],
                           force_unit=u["force"])
    # what a user will load (the file lands only when the whole command has succeeded): the JSON
    # text read back through the same validation as load_filter
    filt = filter_from_dict(json.loads(json.dumps(written)), source=str(output))
    if c_header_path is not None:
        write_c_header(c_header_path, c_header(filt, model_source=str(model), provenance=prov), force=force)

    poles = filt.poles()
    r = mf.reduced
    click.echo(f"Cancellation filter from {model}: m = {r.mass:.6g} {u['mass']}, b = {r.damping:.6g} {u['damping']}, "
               f"k = {r.stiffness:.6g} {u['stiffness']} (resonance {r.resonance_hz:.4g} Hz)")
    warp = "no prewarp" if prewarp_hz is None else f"prewarped at {prewarp_hz:g} Hz"
    click.echo(f"  Tustin at {rate_hz:g} Hz, {warp}")
    click.echo("  b = [" + ", ".join(f"{v:.10g}" for v in filt.b) + "]")
    click.echo("  a = [" + ", ".join(f"{v:.10g}" for v in filt.a) + "]")
    click.echo(f"  poles |z| = {', '.join(f'{abs(p):.6f}' for p in poles)} (inside the unit circle)")
    click.echo(f"Wrote {output}" + (f" and {c_header_path}" if c_header_path else ""))


def _prewarp(prewarp_hz) -> str:
    return "without prewarp" if prewarp_hz is None else f"prewarped at {prewarp_hz:g} Hz"


def _prewarp_option(prewarp_hz) -> str:
    return "no --prewarp-hz" if prewarp_hz is None else f"--prewarp-hz {prewarp_hz:g}"
