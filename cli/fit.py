"""``teleid fit``: ETFE of force -> position logs and fits of the full and the reduced master model."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import click

from .common import (
    TestbedSource,
    check_band_nyquist,
    check_band_option,
    command_line,
    echo_notes,
    force_option,
    log_options,
    plot_option,
    read_logs,
    working,
)
from .fit_axes import DelayList


@click.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
                metavar="LOG...")
@click.option("-o", "--output", "out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              metavar="MODEL.json",
              help="MODEL.json to write.")
@click.option("--smooth", type=click.IntRange(min=1), default=5, show_default=True,
              help="Boxcar width of the ETFE smoothing [bins].")
@click.option("--estimator", type=click.Choice(["auto", "etfe", "h1"]), default="auto", show_default=True,
              help="etfe: the paper's mean of DFT ratios; h1: cross- over auto-spectrum; auto: etfe when every "
                   "trial plays the same force, else h1.")
@click.option("--log-smooth", is_flag=True, help="Smooth over a constant relative bandwidth (SMOOTH % of f).")
@click.option("--band", "band_hz", type=(float, float), default=None, metavar="LO HI", callback=check_band_option,
              help="Fit band of the reduced model [Hz] (default: around the structural mode).")
@click.option("--full-band", "full_band_hz", type=(float, float), default=None, metavar="LO HI",
              callback=check_band_option,
              help="Fit band of the full model [Hz] (default: every trustworthy bin).")
@click.option("--loop", "loop_path", type=TestbedSource(), default=None, metavar="LOOP.json|NAME",
              help="Loop file (slave, environment, loop) or a bundled testbed's name (default, backlash, "
                   "realistic): tune the reduced model for the largest worst-case stable force gain.")
@click.option("--prewarp-hz", "prewarp_hz", type=float, default=None, metavar="F",
              help="With --loop: tune for the filter `teleid export --prewarp-hz` will make [Hz].")
@click.option("--model", "which", type=click.Choice(["full", "reduced", "both"]), default="both", show_default=True,
              help="Which models to fit: the full two-mass model (Fig. 7a), the reduced cancellation model "
                   "(Eq. 7), or both.")
@log_options
@click.option("--sensor", "sensor_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              metavar="SENSOR.json",
              help="The identification sensor as you know it (a testbed's sensor keys: output_kind, gain, "
                   "highpass_hz/order, lowpass_hz/order, latency_s): held fixed, never in the filter.")
@click.option("--delay/--no-delay", default=None,
              help="Always fit a delay, or never (default: when held-out records show one).")
@click.option("--delay-ms", "delay_ms", type=DelayList(), default=None, metavar="MS",
              help="The device's delay as you know it [ms]: held fixed, not fitted (the filter carries it); for an "
                   "N-axis log one for every axis or one per axis (0.2,0.4,0.1).")
@click.option("--axis", "axis", default=None, metavar="NAME",
              help="Of an N-axis log played one axis at a time, fit this axis's own segment with the one-axis fit "
                   "(its full two-mass model); without it an N-axis log gets the coupled fit.")
@click.option("--min-attenuation", type=click.FloatRange(min=1.0), default=2.0, show_default=True,
              help="The held-out attenuation around the mode a cancellation model needs to be good.")
@click.option("--detrend", is_flag=True, help="Remove each record's mean force and output first (offsets).")
@click.option("--intersample", type=click.Choice(["zoh", "bl"]), default=None,
              help="Force between samples: zoh = held by a DAC, bl = band-limited (default: chosen from the data).")
@click.option("--etfe-out", "etfe_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              metavar="ETFE.h5", help="Write the ETFE (f, complex response, magnitude, phase, uncertainty) as HDF5.")
@plot_option("Write the paper's Fig. 10 (png, pdf or svg, from the extension).")
@click.option("--explain", is_flag=True,
              help="Print each model's table of structures: every row fitted, its held-out chi2, the one chosen.")
@force_option
def fit(logs, out, smooth, estimator, log_smooth, band_hz, full_band_hz, loop_path, prewarp_hz, which, log_read,
        sensor_path, delay, delay_ms, axis, min_attenuation, detrend, intersample, etfe_path, plot_path, explain,
        force):
    """Estimate the master's frequency response from LOG files and fit its models (paper Sec. 5).

    The ETFE is the paper's: per trial DFT(position)/DFT(force), averaged in the complex domain,
    magnitude and phase smoothed by a boxcar, with the record's end-point leakage removed. The full
    model (Fig. 7a) and the reduced cancellation model (Eq. 7) are fitted to it, with the chain
    (delay, drive, sensor) the data support, chosen and judged by how well each predicts a record
    it was not fitted to. An N-axis log gets the N x N response and the coupled reduced model
    (M s^2 + B s + K)^-1 instead (cli/fit_axes.py), unless --axis picks one axis.
    """
    from sysid.checks import check_prewarp
    from sysid.identification.identify import FitOptions
    from sysid.io.atomic import check_outputs, write_json_atomic
    from sysid.io.model_file import LoopSpec, model_document
    from sysid.io.provenance import provenance
    from sysid.pipeline import LoopTuning, amplification, estimate, fit_models

    check_outputs([out, etfe_path, plot_path], force=force)
    if delay_ms is not None and delay is not None:
        raise click.UsageError("--delay-ms states the delay; --delay/--no-delay ask for it to be fitted or not")
    testbed = None
    if loop_path is not None:
        from sysid.io.testbed_file import load_loop

        loop_file = load_loop(loop_path)
        echo_notes(loop_file.notes)
        testbed = loop_file.testbed
        if which == "full":
            raise click.UsageError("--loop tunes the reduced model; it needs --model reduced or both")
        check_prewarp(prewarp_hz, testbed.loop.rate_hz)
    elif prewarp_hz is not None:
        raise click.UsageError("--prewarp-hz says which filter --loop tunes for; it needs --loop")
    sensor = _declared_sensor(sensor_path, log_read)
    rec = read_logs(logs, log_read)
    if axis is not None:
        from sysid.multiaxis.mimo_response import axis_recording

        rec = axis_recording(rec, axis)
    elif rec.n_axes > 1:
        from .fit_axes import fit_axes, refuse_one_axis_options

        refuse_one_axis_options(click.get_current_context(), rec.n_axes)
        smooth_given = click.get_current_context().get_parameter_source("smooth").name != "DEFAULT"
        fit_axes(rec, logs=logs, out=out, etfe_path=etfe_path, force=force,
                 settings={"smooth": smooth if smooth_given else None, "band_hz": band_hz, "delay": delay,
                           "delay_ms": delay_ms, "min_attenuation": min_attenuation, "sensor": sensor,
                           "sensor_path": sensor_path})
        return
    if isinstance(delay_ms, tuple):
        raise click.UsageError("--delay-ms lists one delay per axis; this log has one axis")
    check_band_nyquist(band_hz, rec.sample_rate_hz, "--band")
    check_band_nyquist(full_band_hz, rec.sample_rate_hz, "--full-band")
    units = _model_units(rec, sensor, log_read, logs, testbed is not None)
    options = {"smooth": smooth, "estimator": estimator, "log_smooth": log_smooth, "detrend": detrend}
    where = ", ".join(str(p) for p in logs)
    with working("estimating the frequency response"):
        fr = estimate(rec, where=where, **options, **({} if intersample is None else {"intersample": intersample}))
    fit_options = FitOptions(model=which, band_hz=band_hz, full_band_hz=full_band_hz, delay=delay,
                             delay_s=None if delay_ms is None else delay_ms * 1e-3, intersample=intersample,
                             sensor=None if sensor is None else sensor.chain,
                             settled=frozenset() if sensor is None else sensor.settled,
                             polarity=None if sensor is None else sensor.polarity, min_attenuation=min_attenuation)
    loop_tuning = None if testbed is None else LoopTuning(testbed, str(loop_path), prewarp_hz)
    with working("fitting the models" + ("" if testbed is None else ", then tuning for the loop")):
        result = fit_models(fr, fit_options, loop=loop_tuning, where=where)
    if result.intersample.intersample != fr.intersample:
        fr = replace(fr, intersample=result.intersample.intersample)

    prov = provenance(command_line(), inputs=[str(p) for p in logs],
                      options={**options, "band_hz": band_hz, "full_band_hz": full_band_hz,
                               "loop": None if loop_path is None else str(loop_path), "model": which,
                               "delay": delay, "delay_ms": delay_ms, "sensor": None if sensor_path is None else
                               str(sensor_path), "min_attenuation": min_attenuation, "intersample": fr.intersample,
                               "intersample_reason": result.intersample.reason, "input": log_read["input_name"],
                               "output": log_read["output_name"], "output_kind": rec.output_kind,
                               "rate_hz": log_read["rate_hz"],
                               "force_constant": None if log_read["force_constant"] is None else
                               log_read["force_constant"].n_per_unit})
    loop = None if testbed is None else LoopSpec(testbed.loop.rate_hz, testbed.loop.delay_samples)
    doc = model_document(result, write_full=which in ("full", "both"), loop=loop, provenance=prov, units=units,
                         sensor=None if sensor is None else sensor.raw)
    if etfe_path is not None:
        from sysid.io.etfe_file import write_etfe

        write_etfe(etfe_path, fr, attrs={"tool_version": doc["provenance"]["tool_version"],
                                         "command": doc["provenance"]["command"]}, force=force,
                   position_unit=units["position"], force_unit=units["force"])
    write_json_atomic(out, doc, force=force)
    if plot_path is not None:
        with working(f"drawing {plot_path}"):  # every bin of a long log
            _plot(plot_path, fr, result, (units["position"], units["force"]))
    from cli.fit_summary import explain_lines, summary, warnings

    click.echo(summary(result, fr, doc["units"], [out, etfe_path, plot_path],
                       amplification=amplification(doc, fr, str(out))))
    if explain:
        click.echo("\n".join(explain_lines(result)))
    for text in warnings(result, which):
        click.echo(f"warning: {text}", err=True)


def _model_units(rec, sensor, log_read: dict, logs, with_loop: bool) -> dict:
    """MODEL.json's ``units``: the log's (in m with a declared sensor gain, which converts the logged
    output to metres). ``--force-constant`` must have converted something, and ``--loop`` needs the
    loop's m and N (its slave and wall are in them)."""
    from sysid.errors import ParameterError
    from sysid.io.model_file import units_for_log
    from sysid.io.units import require_loop_units

    if log_read["force_constant"] is not None and rec.force_unit == "N" \
            and "force_converted_from" not in rec.attrs:
        raise ParameterError("--force-constant converts a force in A or V to N; the logs' force is in N already")
    position = rec.position_unit if sensor is None or sensor.polarity is None else "m"
    units = units_for_log(position, rec.force_unit)
    if with_loop:
        require_loop_units(units, ", ".join(str(p) for p in logs), "the loop --loop tunes for")
    return units


def _declared_sensor(sensor_path, log_read: dict):
    """The SENSOR.json declared (None without ``--sensor``); its output kind fills ``--output-kind``
    and may not contradict it."""
    if sensor_path is None:
        return None
    from sysid.io.sensor_file import load_sensor

    sensor = load_sensor(sensor_path)
    if sensor.output_kind is not None:
        given = log_read.get("output_kind")
        if given is not None and given != sensor.output_kind:
            raise click.UsageError(f"--output-kind {given} contradicts {sensor_path}'s output_kind "
                                   f"{sensor.output_kind}")
        log_read["output_kind"] = sensor.output_kind
    return sensor


def _plot(plot_path, fr, result, units) -> None:
    """Fig. 10: the ETFE with the fitted models and their bands, written to ``plot_path``."""
    import numpy as np

    from sysid import plots

    full, reduced = result.full, result.reduced
    # models on their own dense log grid, so a lightly damped peak is drawn, not sampled at the bins
    grid = np.geomspace(fr.f_hz[0], fr.f_hz[-1], 800)
    curves = []
    if full.model is not None:
        curves.append(plots.ModelCurve("full model", grid, full.chain.response(
            full.model, grid, fr.sample_rate_hz, output_kind=fr.output_kind, intersample=fr.intersample),
            supported=bool(full.supported), reason=full.message))
    if reduced is not None:
        curves.append(plots.ModelCurve("reduced (cancellation) model", grid, reduced.chain.response(
            reduced.model, grid, fr.sample_rate_hz, output_kind=fr.output_kind, intersample=fr.intersample,
            method=reduced.filter_method)))
    bands = [("full-model fit band", full.band_hz)] if full.model is not None else []
    if reduced is not None:
        bands.append(("reduced-model fit band", reduced.band_hz))
    plots.save(plots.fit_plot(fr, curves, units=units, bands=bands), plot_path)
