"""``teleid export`` of an N-axis MODEL.json: the coupled filter as FILTER.json's ``state_space`` and a C header.

The filter is the exact zero-order hold of the coupled model (M s^2 + B s + K)^-1 through each
axis's fitted delay at the loop's rate (:func:`sysid.cancellation.coupled_filter.export_coupled_filter`);
its header's step takes the N applied forces and writes the N predicted positions
(:mod:`sysid.io.coupled_c_header`).
"""

from __future__ import annotations

import click

from cli.common import command_line


def export_axes(ctx: click.Context, loop_rate_hz) -> None:
    """The export command's work for an N-axis model (``ctx.params`` its options; ``loop_rate_hz`` the rate
    it resolved from --loop-rate or the deprecated --rate)."""
    from sysid.cancellation.coupled_filter import export_coupled_filter
    from sysid.errors import InputError
    from sysid.io.atomic import check_outputs
    from sysid.io.c_header import c_prefix, check_prefix
    from sysid.io.coupled_c_header import coupled_c_header, write_coupled_c_header
    from sysid.io.coupled_filter_file import write_coupled_filter
    from sysid.io.model_file import read_coupled_model
    from sysid.io.provenance import provenance
    from sysid.state_space import ss_float32_deviation

    p = ctx.params
    if p["prewarp_hz"] is not None:
        raise click.UsageError("--prewarp-hz: an N-axis filter is the exact zero-order hold, which has no prewarp")
    if p["mat_path"] is not None:
        raise click.UsageError("--mat writes a one-axis filter's b and a; an N-axis filter is its FILTER.json's "
                               "state_space (scipy.io.savemat of it for MATLAB's ss(A, B, C, D, T))")
    header = p["c_header_path"]
    check_outputs([p["output"], header], force=p["force"])
    prefix = None if header is None else check_prefix(p["prefix"] if p["prefix"] is not None
                                                      else c_prefix(header.name))
    mf = read_coupled_model(p["model"])
    warnings = []
    if mf.verdict != "good":
        why = "has no quality.verdict" if mf.verdict is None else f"has quality.verdict {mf.verdict!r}"
        if not p["accept_poor"]:
            raise InputError(f"{mf.source}: the coupled model {why}{f' ({mf.reason})' if mf.reason else ''}; a filter "
                             "from it may cancel the wrong motion. Fix the identification, or use it anyway with "
                             "--accept-poor")
        warnings.append(f"{mf.source}: the coupled model {why}; used because of --accept-poor")
    exported = export_coupled_filter(mf, loop_rate_hz=loop_rate_hz, include_delay=not p["without_delay"])
    filt = exported.filter
    prov = provenance(command_line(), model=str(p["model"]), rate_hz=filt.sample_rate_hz,
                      rate_source=exported.rate_source, include_delay=not p["without_delay"])
    units = [u.get("position", "m") for u in mf.axis_units], [u.get("force", "N") for u in mf.axis_units]
    write_coupled_filter(p["output"], filt, provenance=prov, force=p["force"], position_unit=",".join(units[0]),
                         force_unit=",".join(units[1]))
    deviation = None
    if header is not None:
        if p["c_type"] == "float":
            deviation = ss_float32_deviation(filt.system)
        write_coupled_c_header(header, coupled_c_header(filt, prefix=prefix, c_type=p["c_type"],
                                                        model_source=str(p["model"]), provenance=prov,
                                                        float_deviation=deviation), force=p["force"])
    _summary(mf, exported, header, prefix, p["c_type"], deviation)
    click.echo("Wrote " + ", ".join(str(x) for x in (p["output"], header) if x is not None))
    for text in warnings:
        click.echo(f"warning: {text}", err=True)


def _summary(mf, exported, header, prefix, c_type, deviation) -> None:
    filt = exported.filter
    s = filt.system
    modes = ", ".join(f"{m.frequency_hz:.4g} Hz" for m in mf.model.modes())
    click.echo(f"Coupled cancellation filter from {mf.source}: {s.n_inputs} axes ({', '.join(mf.axis_names)}), "
               f"modes {modes}")
    click.echo(f"  exact zero-order hold, at {s.sample_rate_hz:g} Hz ({exported.rate_source}); {s.n_states} states")
    for name, c in zip(mf.axis_names, filt.chains or ()):
        click.echo(f"  axis {name}: delay {c.delay_s * 1e3:.4g} ms = {c.delay_s * s.sample_rate_hz:.4g} samples")
    radius = max(abs(p) for p in s.poles())
    click.echo(f"  largest pole |z| = {radius:.6f} (inside the unit circle)")
    if header is not None:
        n = s.n_inputs
        click.echo(f"  C header: {c_type}, prefix {prefix} ({prefix}_t, {prefix}_init, {prefix}_step(f, force[{n}], "
                   f"x_hat[{n}]), {prefix.upper()}_H)")
        if deviation is not None:
            from sysid.io.coupled_c_header import coupled_deviation_text

            click.echo(f"  float vs double: worst deviation {coupled_deviation_text(deviation)}")
