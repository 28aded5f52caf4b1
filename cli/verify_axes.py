"""``teleid verify`` of an N-axis (coupled) model: per-axis and coupled attenuation on the model and
on the data (:mod:`sysid.cancellation.coupled_verify`), as text and in ``--json``."""

from __future__ import annotations

import click

from .common import command_line, working

# teleid verify's options for the one-axis loop and filter that the coupled verify does not take
ONE_AXIS_ONLY = {"--loop": "loop_path", "--prewarp-hz": "prewarp_hz", "--filter": "filter_path",
                 "--plot": "plot_path", "--lambda": "lam"}


def coupled_model_or_none(path):
    """The :class:`sysid.io.model_file.CoupledModelFile` at ``path``, or None for a one-axis model."""
    from sysid.io.atomic import read_json
    from sysid.io.model_file import MAX_MODEL_BYTES, coupled_model_from_dict, is_coupled_model

    d = read_json(path, what="model", max_bytes=MAX_MODEL_BYTES)
    return coupled_model_from_dict(d, source=str(path)) if is_coupled_model(d) else None


def verify_axes(mf, rec, *, model, logs, settings: dict, json_path, force: bool) -> None:
    """Run the coupled verify, write ``--json``, print the summary, exit 1 below ``--min-attenuation``."""
    from click.core import ParameterSource

    from sysid.cancellation.coupled_verify import verify_coupled
    from sysid.io.atomic import write_json_atomic
    from sysid.io.provenance import provenance

    ctx = click.get_current_context()
    for flag, name in ONE_AXIS_ONLY.items():
        if ctx.get_parameter_source(name) not in (None, ParameterSource.DEFAULT):
            raise click.UsageError(f"{flag} applies to a one-axis model; {model} is a {mf.n_axes}-axis coupled model")
    smooth = settings["smooth"] if ctx.get_parameter_source("smooth") != ParameterSource.DEFAULT else None
    with working(f"verifying the coupled cancellation on {rec.n_trials} trial(s)"):
        r = verify_coupled(mf, rec, band_hz=settings["band_hz"], include_delay=settings["include_delay"],
                           smooth=smooth)
    minimum = settings["min_attenuation"]
    passed = None if minimum is None else r.data.coupled_median >= minimum
    if json_path is not None:
        d = r.to_dict()
        d["check"] = None if minimum is None else {"min_attenuation": minimum, "passed": passed,
                                                   "band_hz": list(r.band_hz), "data_median": r.data.coupled_median}
        d["provenance"] = provenance(command_line(), model=str(model), logs=[str(p) for p in logs])
        write_json_atomic(json_path, d, force=force)
    click.echo(summary(r, model, logs))
    for w in r.warnings:
        click.echo(f"warning: {w}", err=True)
    where = f"over {r.band_hz[0]:.4g}-{r.band_hz[1]:.4g} Hz"
    if passed is False:
        click.echo(f"FAIL: data-based median coupled attenuation {r.data.coupled_median:.3g} {where} is below "
                   f"--min-attenuation {minimum:g}", err=True)
        ctx.exit(1)
    if passed:
        click.echo(f"PASS: data-based median coupled attenuation {r.data.coupled_median:.3g} {where} >= {minimum:g}")


def _v(x: float) -> str:
    return "exact" if x == float("inf") else "n/a" if x != x else f"{x:.3g}"


def summary(r, model, logs) -> str:
    names = r.axis_names
    lines = [f"Coupled cancellation of {model} ({len(names)} axes) on {len(logs)} log(s), {r.n_trials} trial(s)"
             + ("" if r.include_delay else ", the filter without its delays"),
             f"  band {r.band_hz[0]:.4g}-{r.band_hz[1]:.4g} Hz ({r.band_source}), {r.n_bins} bins",
             "  attenuation                                  on the data        on the model",
             "                                               min    median     min    median"]
    for label, d, m in (("coupled 1/sigma_max((G - G_hat) G^-1)", (r.data.coupled_min, r.data.coupled_median),
                         (r.model.coupled_min, r.model.coupled_median)),
                        ("per-axis filters, coupled figure", (r.data.diagonal_min, r.data.diagonal_median),
                         (r.model.diagonal_min, r.model.diagonal_median))):
        lines.append(f"    {label:41s} {_v(d[0]):>7} {_v(d[1]):>8}   {_v(m[0]):>7} {_v(m[1]):>8}")
    lines.append(f"    coupled, around the modes: {_v(r.data.coupled_at_modes)} on the data, "
                 f"{_v(r.model.coupled_at_modes)} on the model")
    for i, a in enumerate(names):
        lines.append(f"    axis {a}: coupled reading 1/||E[{a}, :]|| {_v(r.data.coupled_per_axis[i])} (data), "
                     f"{_v(r.model.coupled_per_axis[i])} (model); one-axis |G_ii|/|G_ii - G_hat_ii| median "
                     f"{_v(r.data.per_axis_median[i])} (data), {_v(r.model.per_axis_median[i])} (model)")
    return "\n".join(lines)
