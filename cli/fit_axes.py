"""``teleid fit`` on an N-axis log: the N x N response, the coupled reduced model, its summary.

:mod:`cli.fit` hands an N-axis recording here (``--axis NAME`` instead fits one axis's segment with
the one-axis fit). The options that shape only the one-axis fit are refused by name; ``--delay-ms``
takes one delay for every axis or one per axis (``0.2,0.4,0.1``), ``--sensor`` one sensor for every
axis (its output kind, gain and latency).
"""

from __future__ import annotations

import click

from .common import command_line, working

# teleid fit's options that the coupled fit does not take (the option's name -> its parameter)
ONE_AXIS_ONLY = {"--loop": "loop_path", "--prewarp-hz": "prewarp_hz", "--model": "which", "--estimator": "estimator",
                 "--log-smooth": "log_smooth", "--full-band": "full_band_hz", "--intersample": "intersample",
                 "--detrend": "detrend", "--plot": "plot_path"}


class DelayList(click.ParamType):
    """``--delay-ms``: one delay [ms] >= 0 (a float, as for one axis), or one per axis, comma-separated (a tuple)."""

    name = "ms[,ms...]"

    def convert(self, value, param, ctx):
        if isinstance(value, (float, tuple)):
            return value
        try:
            values = [float(v) for v in str(value).split(",")]
        except ValueError:
            self.fail(f"{value!r} is not a delay in ms or a comma-separated list of them", param, ctx)
        if any(not v >= 0 for v in values):
            self.fail(f"{value!r}: delays must be >= 0", param, ctx)
        return values[0] if len(values) == 1 else tuple(values)


def refuse_one_axis_options(ctx: click.Context, n_axes: int) -> None:
    """A usage error naming the first one-axis option given for an N-axis log."""
    from click.core import ParameterSource

    for flag, name in ONE_AXIS_ONLY.items():
        if ctx.get_parameter_source(name) not in (None, ParameterSource.DEFAULT):
            raise click.UsageError(f"{flag} applies to the one-axis fit; the log has {n_axes} axes (--axis NAME "
                                   "fits one axis's segment with it)")


def fit_axes(rec, *, logs, out, settings: dict, etfe_path, force: bool) -> None:
    """Estimate G, fit the coupled model, write MODEL.json (and ``--etfe-out``), print the summary."""
    from sysid.errors import FitError
    from sysid.io.atomic import write_json_atomic
    from sysid.io.model_file import coupled_model_document
    from sysid.io.provenance import provenance
    from sysid.multiaxis.coupled_fit import fit_coupled
    from sysid.multiaxis.mimo_response import matrix_response_from_recording

    n = rec.n_axes
    options = _options(settings, n)
    where = ", ".join(str(p) for p in logs)
    with working("estimating the N x N response"):
        mr = matrix_response_from_recording(rec, smooth=settings["smooth"])
    try:
        with working("fitting the coupled model"):
            result = fit_coupled(mr, options)
    except FitError as exc:
        raise FitError(f"{where}: {exc}") from None
    names = rec.axis_names or tuple(str(i + 1) for i in range(n))
    units = rec.axis_units or ((rec.position_unit, rec.force_unit),) * n
    sensor = settings.get("sensor")
    prov = provenance(command_line(), inputs=[str(p) for p in logs],
                      options={"smooth": mr.smooth_bins, "band_hz": settings["band_hz"], "delay": settings["delay"],
                               "delay_ms": settings["delay_ms"], "min_attenuation": settings["min_attenuation"],
                               "sensor": None if sensor is None else str(settings["sensor_path"]),
                               "output_kind": rec.output_kind, "n_axes": n})
    doc = coupled_model_document(result, mr, provenance=prov, axis_names=names, axis_units=units,
                                 sensor=None if sensor is None else sensor.raw)
    if etfe_path is not None:
        from sysid.io.etfe_file import write_matrix_etfe

        write_matrix_etfe(etfe_path, mr, attrs={"tool_version": prov["tool_version"], "command": prov["command"]},
                          force=force)
    write_json_atomic(out, doc, force=force)
    click.echo(summary(result, mr, names, units, [out, etfe_path]))
    if result.verdict != "good":
        click.echo(f"warning: the coupled model is {result.verdict}: {result.reason}", err=True)


def _options(settings: dict, n: int):
    """CoupledFitOptions from the command's settings; per-axis lists checked against N."""
    from sysid.chain import SensorHighpass, SensorLowpass
    from sysid.multiaxis.coupled_fit import CoupledFitOptions

    delay_ms = settings["delay_ms"]
    delays = None
    if delay_ms is not None:
        delays = tuple(1e-3 * v for v in (delay_ms if isinstance(delay_ms, tuple) else (delay_ms,) * n))
        if len(delays) != n:
            raise click.UsageError(f"--delay-ms gives {len(delays)} delays for {n} axes")
    sensor = settings.get("sensor")
    kw: dict = {}
    if sensor is not None:
        chain = sensor.chain
        if chain.get(SensorHighpass) is not None or chain.get(SensorLowpass) is not None:
            raise click.UsageError(f"{settings['sensor_path']}: the coupled fit takes a sensor's output_kind, gain "
                                   "and latency_s, not its filters")
        latency = chain.measured_delay_s - chain.delay_s
        kw = {"sensor_gain": (abs(chain.sensor_gain),) * n, "sensor_latency_s": (latency,) * n}
        if sensor.polarity is not None:
            kw["polarity"] = (int(sensor.polarity),) * n
    return CoupledFitOptions(band_hz=settings["band_hz"], delay=settings["delay"], delays_s=delays,
                             min_attenuation=settings["min_attenuation"], **kw)


def _matrix(name: str, m, unit: str) -> str:
    rows = "; ".join(" ".join(f"{v:10.4g}" for v in row) for row in m)
    return f"  {name} [{unit}] = [{rows}]"


def summary(fit, mr, names, units, outputs) -> str:
    """The summary printed on stdout."""
    from sysid.io.model_file import units_for_log

    h = fit.heldout
    shared = {u for u in units}
    u = units_for_log(*units[0]) if len(shared) == 1 else {"mass": "mixed", "damping": "mixed", "stiffness": "mixed"}
    lines = [
        f"response: {mr.n_axes} x {mr.n_axes} from {mr.n_records} record(s) of {mr.n_blocks} blocks ({mr.layout}, "
        f"{mr.record_samples} samples each), {mr.f_hz.size} bins {mr.f_hz[0]:.3g}-{mr.f_hz[-1]:.4g} Hz at "
        f"{mr.sample_rate_hz:g} Hz, H1, smooth {mr.smooth_bins}; multiple coherence median {fit.coherence_median:.3f}",
        f"coupled reduced model ({fit.structure}), band {fit.band_hz[0]:.4g}-{fit.band_hz[1]:.4g} Hz "
        f"({fit.band_reason})",
    ]
    for m, sd in zip(fit.model.modes(), fit.mode_uncertainties_hz, strict=False):
        shape = ", ".join(f"{v:+.2f}" for v in m.shape)
        lines.append(f"  mode {m.frequency_hz:.5g} Hz +- {sd:.2g}, damping ratio {m.damping_ratio:.3g}, "
                     f"shape ({shape})")
    lines += [_matrix("M", fit.model.mass_matrix, u["mass"]), _matrix("B", fit.model.damping_matrix, u["damping"]),
              _matrix("K", fit.model.stiffness_matrix, u["stiffness"])]
    source = "declared" if fit.polarity_source == "declared" else "from the data"
    for i, name in enumerate(names):
        delay = f"{1e3 * fit.chains.delays_s[i]:.4g} ms" if fit.structure.endswith("+delay") else "none"
        lines.append(f"  axis {name}: delay {delay}, polarity {fit.chains.polarity[i]:+d} ({source})")
    per_axis = ", ".join(f"{a} {v:.3g}" for a, v in zip(names, h.per_axis_attenuation, strict=True))
    lines += [
        f"  held-out ({h.method}, {h.n_records} records): coupled attenuation 1/sigma_max((G - G_hat) G^-1) median "
        f"{h.attenuation_median:.3g} over the band, {h.attenuation_at_modes:.3g} around the modes; per axis "
        f"|X|/|X - X_hat| {per_axis}; chi2 {h.chi2:.3g} (the other records' own estimate: {h.chi2_ceiling:.3g})",
        "  tried (held-out chi2): " + ", ".join(f"{k} {v:.3g}" for k, v in fit.tried.items()),
        f"  verdict: {fit.verdict.upper()} ({fit.reason})",
        "wrote " + ", ".join(str(p) for p in outputs if p is not None),
    ]
    return "\n".join(lines)
