"""``teleid export``: discretise the cancellation model for the servo loop (paper Sec. 6)."""

from __future__ import annotations

from pathlib import Path

import click

from cli.common import force_option, verdict_gate


@click.command()
@click.argument("model", type=click.Path(exists=True, dir_okay=False, path_type=Path), metavar="MODEL.json")
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              metavar="FILTER.json", help="FILTER.json to write.")
@click.option("--loop-rate", "loop_rate_hz", type=click.FloatRange(min=0, min_open=True), default=None, metavar="HZ",
              help="The real-time loop's rate [Hz] (default: the loop's rate for a model tuned with fit --loop, "
                   "else the log's sample rate). The continuous model is discretised at this rate.")
@click.option("--rate", "old_rate_hz", type=click.FloatRange(min=0, min_open=True), default=None, metavar="HZ",
              hidden=True,
              help="Deprecated name of --loop-rate (removed in the next release; in fit, --rate is the log's rate).")
@click.option("--prewarp-hz", "prewarp_hz", type=float, default=None, metavar="F",
              help="Prewarp the Tustin map at this frequency [Hz] (below Nyquist; models without delay or "
                   "drive pole; 0: no prewarp). Default: at the model's resonance when it was fitted to a "
                   "band-limited log (etfe.intersample bl), the tuning's for a model tuned with --loop, else none.")
@click.option("--without-delay", is_flag=True,
              help="Leave the fitted delay out of the filter: it is the identification sensor's latency, which "
                   "the loop's encoder does not have (default: a drive or loop latency, kept).")
@click.option("--accept-poor", is_flag=True,
              help="Export a reduced model whose quality.verdict is not 'good' (or that has none), with a warning.")
@click.option("--c-header", "c_header_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              metavar="HEADER.h",
              help="Also write a self-contained C99 header implementing the filter.")
@click.option("--prefix", default=None, metavar="NAME",
              help="C prefix of the header's type, functions, macros and include guard (default: from the "
                   "header's file name), so one program can include one header per axis.")
@click.option("--c-type", "c_type", type=click.Choice(["double", "float"]), default="double", show_default=True,
              help="The header's arithmetic; float for microcontrollers (its deviation from double is printed).")
@click.option("--mat", "mat_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              metavar="FILTER.mat",
              help="Also write the filter as a MATLAB file (b, a, sos, rate, reduced parameters).")
@force_option
def export(model, output, loop_rate_hz, old_rate_hz, prewarp_hz, without_delay, accept_poor, c_header_path, prefix,
           c_type, mat_path, force):
    """Write the cancellation filter of MODEL.json (and optionally a C header and a MATLAB file).

    An N-axis MODEL.json (fit of an N-axis log) gives the coupled filter: FILTER.json's state_space
    (A, B, C, D at the loop rate) and a C header whose step takes the N forces and writes the N
    predicted positions.

    The filter maps the applied motor force [N] to the predicted induced motor position [m]
    (lfilter convention, a[0] = 1; the model's units when its log had others, named in the file's
    units, input and output and the header's comments); subtract its output from the measured position
    before commanding the slave
    (Eq. 5). A bare reduced model is discretised with Tustin (paper Sec. 6); one fitted with a delay
    or a drive pole with the exact zero-order hold of that chain, the delay inside b.
    """
    from cli.common import command_line
    from sysid.cancellation.filter_design import export_filter
    from sysid.errors import InputError
    from sysid.io.atomic import check_outputs
    from sysid.io.c_header import c_header, c_prefix, check_prefix, write_c_header
    from sysid.io.filter_file import write_filter
    from sysid.io.model_file import load_model
    from sysid.io.provenance import provenance

    if prefix is not None and c_header_path is None:
        raise click.UsageError("--prefix names the C header's symbols; it needs --c-header")
    if c_type != "double" and c_header_path is None:
        raise click.UsageError("--c-type chooses the C header's arithmetic; it needs --c-header")
    if old_rate_hz is not None:
        if loop_rate_hz is not None:
            raise click.UsageError("--rate is the deprecated name of --loop-rate; give only --loop-rate")
        click.echo("warning: export --rate is deprecated and will be removed in the next release: use --loop-rate "
                   "(in fit, --rate is the log's sample rate)", err=True)
        loop_rate_hz = old_rate_hz
    from sysid.io.atomic import read_json
    from sysid.io.model_file import MAX_MODEL_BYTES, is_coupled_model

    if is_coupled_model(read_json(model, what="model", max_bytes=MAX_MODEL_BYTES)):
        from cli.export_axes import export_axes

        export_axes(click.get_current_context(), loop_rate_hz)
        return
    check_outputs([output, c_header_path, mat_path], force=force)
    if c_header_path is not None:
        prefix = check_prefix(prefix if prefix is not None else c_prefix(c_header_path.name))
    mf = load_model(model)
    if mf.reduced is None:
        raise InputError(f"{model}: holds no reduced model (section 'reduced' is null); "
                         "refit with --model reduced or both")
    warnings = verdict_gate(mf, "reduced", accept_poor=accept_poor, risk="a filter from it may cancel the wrong motion")
    exported = export_filter(mf, loop_rate_hz=loop_rate_hz, prewarp_hz=prewarp_hz, include_delay=not without_delay)
    filt = exported.filter
    warnings += exported.warnings
    prov = provenance(
        command_line(),
        model=str(model),
        model_created=_created(mf.raw),
        rate_hz=filt.sample_rate_hz,
        rate_source=exported.rate_source,
        prewarp_hz=prewarp_hz,
        include_delay=not without_delay,
    )
    u = mf.units
    written = write_filter(output, filt, provenance=prov, force=force, position_unit=u["position"],
                           force_unit=u["force"], model_chain=mf.reduced_chain)
    deviation = None
    if c_header_path is not None:
        if c_type == "float":
            from sysid.sampled import float32_deviation

            deviation = float32_deviation(filt)
            if deviation[1] > 0.01:
                warnings.append(f"in float the filter deviates from the double one by {deviation[1]:.2g} of its "
                                "largest output over a random force: use --c-type double")
        write_c_header(c_header_path, c_header(filt, model_source=str(model), provenance=prov, prefix=prefix,
                                               c_type=c_type, float_deviation=deviation, units=u), force=force)
    if mat_path is not None:
        from sysid.io.filter_mat import write_filter_mat

        write_filter_mat(mat_path, written, force=force)

    _summary(mf, model, exported, without_delay, c_header_path, prefix, c_type, deviation)
    click.echo("Wrote " + ", ".join(str(p) for p in (output, c_header_path, mat_path) if p is not None))
    for text in warnings:
        click.echo(f"warning: {text}", err=True)


def _summary(mf, model, exported, without_delay, c_header_path, prefix, c_type, deviation) -> None:
    r, u, filt = mf.reduced, mf.units, exported.filter
    click.echo(f"Cancellation filter from {model}: m = {r.mass:.6g} {u['mass']}, b = {r.damping:.6g} {u['damping']}, "
               f"k = {r.stiffness:.6g} {u['stiffness']} (resonance {r.resonance_hz:.4g} Hz)")
    if filt.method == "tustin":
        warp = "no prewarp" if filt.prewarp_hz is None else f"prewarped at {filt.prewarp_hz:g} Hz"
        how = f"Tustin, {warp}"
    else:
        how = "exact zero-order hold of the delayed chain"
    click.echo(f"  {how}, at {filt.sample_rate_hz:g} Hz ({exported.rate_source}; the log: {mf.sample_rate_hz:g} Hz)")
    chain = mf.reduced_chain
    if chain.delay_s:
        if without_delay:
            click.echo(f"  fitted delay {chain.delay_s * 1e3:.4g} ms left out (--without-delay)")
        else:
            steps = filt.delay_s * filt.sample_rate_hz
            click.echo(f"  delay {filt.delay_s * 1e3:.4g} ms = {steps:.4g} samples at {filt.sample_rate_hz:g} Hz, "
                       f"inside b ({int(steps + 1e-9) + 1} leading zeros, the fraction in the other coefficients)")
    for factor in filt.chain.factors if filt.chain is not None else ():
        if factor.LABEL != "delay":
            (_, value, unit, _), *_ = factor.shown()
            click.echo(f"  {factor.TITLE} {value:.4g} {unit}")
    if filt.order <= 8:
        click.echo("  b = [" + ", ".join(f"{v:.10g}" for v in filt.b) + "]")
        click.echo("  a = [" + ", ".join(f"{v:.10g}" for v in filt.a) + "]")
    else:
        click.echo(f"  order {filt.order}: b and a have {filt.order + 1} coefficients each (see the file)")
    poles = [p for p in filt.poles() if p != 0]
    click.echo(f"  poles |z| = {', '.join(f'{abs(p):.6f}' for p in poles)} (inside the unit circle)")
    if c_header_path is not None:
        click.echo(f"  C header: {c_type}, prefix {prefix} ({prefix}_t, {prefix}_init, {prefix}_step, "
                   f"{prefix.upper()}_H)")
        if deviation is not None:
            from sysid.io.c_header import deviation_text

            click.echo(f"  float vs double: worst deviation {deviation_text(deviation)} [{u['position']}]")


def _created(raw: dict):
    prov = raw.get("provenance")
    return prov.get("created") if isinstance(prov, dict) else None
