"""``teleid verify``: how much the cancellation attenuates the internal loop (paper Fig. 11, Eq. 6)."""

from __future__ import annotations

from pathlib import Path

import click

from cli.common import (
    TestbedSource,
    check_band_nyquist,
    check_band_option,
    echo_notes,
    force_option,
    log_options,
    plot_option,
    read_logs,
    working,
)


@click.command()
@click.argument("model", type=click.Path(exists=True, dir_okay=False, path_type=Path), metavar="MODEL.json")
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
                metavar="LOG...")
@click.option("--loop", "loop_path", type=TestbedSource(), default=None, metavar="LOOP.json|NAME",
              help="Loop file (slave, environment, loop) or a bundled testbed's name: also predict the contact "
                   "loop's stability (slave, wall, rate, delay).")
@click.option("-o", "--output", "--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              metavar="VERIFY.json", help="Write the results as JSON (--json is the same option).")
@plot_option("Write the paper's Fig. 11, with --loop also the loop gain (png, pdf or svg, from the extension).")
@click.option("--min-attenuation", "min_attenuation", type=click.FloatRange(min=0, min_open=True), default=None,
              metavar="X",
              help="Exit with status 1 when the data-based median attenuation over the fit band (or --band), "
                   "under the worse reading of an unsettled sensor split, is below this.")
@click.option("--band", "band_hz", type=(float, float), default=None, metavar="LO HI", callback=check_band_option,
              help="Band of interest [Hz] (default: where the logs' coherence is at least 0.5, up to the loop's "
                   "crossover with --loop, else in the fit band).")
@click.option("--lambda", "lam", type=click.FloatRange(min=0, min_open=True), default=1.0, show_default=True,
              help="Force-feedback gain at which --loop reports gain and phase margins.")
@click.option("--prewarp-hz", "prewarp_hz", type=float, default=None, metavar="F",
              help="Prewarp the Tustin map as `teleid export --prewarp-hz` does [Hz] (0: none; default: "
                   "export's).")
@click.option("--filter", "filter_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              metavar="FILTER.json",
              help="Verify this exported FILTER.json instead of discretising the model (same rate as the logs).")
@click.option("--resolution-hz", "resolution_hz", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Resolution of the data's H1 estimate [Hz] (default: a tenth of the structural mode's "
                   "half-power width, at most a twentieth of the band).")
@click.option("--smooth", type=click.IntRange(min=1), default=None,
              help="Accepted for existing command lines and changes nothing: the data's figure is a Welch H1 "
                   "estimate at the resolution the band needs (--resolution-hz), not a smoothed ETFE.")
@click.option("--without-delay", is_flag=True,
              help="Verify the filter `teleid export --without-delay` makes (the fitted delay left out).")
@log_options
@force_option
def verify(model, logs, loop_path, json_path, plot_path, min_attenuation, band_hz, lam, prewarp_hz, filter_path,
           resolution_hz, smooth, without_delay, log_read, force):
    """Check the cancellation of MODEL.json against LOG files: attenuation from the model and the data.

    Data-based (first): the exported filter's prediction, through the sensor's own chain and nothing
    else, is subtracted from each trial's logged output and the H1 estimate of what remains (Welch,
    averaged over segments and trials at the resolution the band needs) is compared with that of the
    raw output, beside the noise ceiling of that estimate. Model-based: the fitted full model
    |Gf| / |Gf - Ghat|. Both are summarised over the band of interest and the fit band, under every
    reading of a fitted factor the data cannot tell the sensor's from the device's (the worse one
    is the headline); every amplification and sign change in the band is a warning. Use held-out
    trials (not those the model was fitted to) for an honest figure.
    """
    from cli.common import command_line
    from sysid.cancellation.verify import VerifyOptions
    from sysid.cancellation.verify import verify as run_verify
    from sysid.io.atomic import check_outputs, write_json_atomic
    from sysid.io.model_file import load_model
    from sysid.io.provenance import provenance
    from sysid.io.testbed_file import load_loop

    check_outputs([json_path, plot_path], force=force)
    from cli.verify_axes import coupled_model_or_none

    coupled = coupled_model_or_none(model)
    if coupled is not None:  # an N-axis model: per-axis and coupled attenuation (cli/verify_axes.py)
        from cli.verify_axes import verify_axes

        verify_axes(coupled, read_logs(logs, log_read), model=model, logs=logs, json_path=json_path, force=force,
                    settings={"band_hz": band_hz, "include_delay": not without_delay, "smooth": smooth,
                              "min_attenuation": min_attenuation})
        return
    mf = load_model(model)
    rec = read_logs(logs, log_read)
    check_band_nyquist(band_hz, rec.sample_rate_hz, "--band")
    testbed = None
    if loop_path is not None:
        loop_file = load_loop(loop_path)
        echo_notes(loop_file.notes)
        testbed = loop_file.testbed
    mf, cancellation_filter = _in_the_logs_units(mf, filter_path, rec, log_read["force_constant"],
                                                 with_loop=testbed is not None)
    with working(f"verifying the cancellation on {rec.n_trials} trial(s)"):  # ETFEs, filter, loop: seconds
        result = run_verify(mf, rec, VerifyOptions(band_hz=band_hz, testbed=testbed, lam=lam, prewarp_hz=prewarp_hz,
                                                   resolution_hz=resolution_hz,
                                                   cancellation_filter=cancellation_filter,
                                                   include_delay=not without_delay))
    checked = result.check_figures
    passed = None if min_attenuation is None else checked.data_median >= min_attenuation
    if json_path is not None:
        d = result.to_dict()
        d["check"] = None if min_attenuation is None else {"min_attenuation": min_attenuation, "passed": passed,
                                                           "band_hz": list(checked.band_hz),
                                                           "data_median": checked.data_median}
        d["units"] = {"position": rec.position_unit, "force": rec.force_unit, "frequency": "Hz",
                      "attenuation": "1", "lambda": "1"}
        d["provenance"] = provenance(command_line(), model=str(model), logs=[str(p) for p in logs],
                                     loop=None if loop_path is None else str(loop_path),
                                     filter=None if filter_path is None else str(filter_path))
        write_json_atomic(json_path, d, force=force)
    if plot_path is not None:
        from sysid.plots import cancellation_plot, save

        with working(f"drawing {plot_path}"):
            save(cancellation_plot(result, units=(rec.position_unit, rec.force_unit), output_kind=rec.output_kind),
                 plot_path)

    _summary(result, mf, model, logs)
    if smooth is not None:
        click.echo(f"note: --smooth {smooth} changes nothing: verify's data figure is a Welch H1 estimate at "
                   f"{result.estimator.resolution_hz:.3g} Hz (--resolution-hz), not a smoothed ETFE", err=True)
    where = f"over {checked.band_hz[0]:.4g}-{checked.band_hz[1]:.4g} Hz ({checked.source}{_reading_words(checked)})"
    if passed is False:
        click.echo(
            f"FAIL: data-based median attenuation {checked.data_median:.3g} {where} is below --min-attenuation "
            f"{min_attenuation:g}",
            err=True,
        )
        click.get_current_context().exit(1)
    if passed:
        click.echo(f"PASS: data-based median attenuation {checked.data_median:.3g} {where} >= {min_attenuation:g}")


def _in_the_logs_units(mf, filter_path, rec, k, *, with_loop: bool):
    """The model (and ``--filter``'s filter) in the logs' units, converted by ``--force-constant`` where
    one of them is in A or V and the others in N, else refused naming both units; with ``--loop`` in
    the loop's m and N as well."""
    from sysid.errors import ParameterError
    from sysid.io.units import filter_in_newtons, model_in_newtons, require_loop_units, same_units

    converted = "force_converted_from" in rec.attrs
    if k is not None and mf.units.get("force") != "N":
        unit = mf.units.get("force")
        mf = model_in_newtons(mf, k)
        converted = True
        echo_notes([f"{mf.source}: the model's force in {unit} is taken in N with the force constant {k.text(unit)}"])
    logs = {"position": rec.position_unit, "force": rec.force_unit}
    # A declared sensor gain converts the logged output to the model's metres (fit --sensor).
    declared = isinstance(mf.raw.get("sensor"), dict) and mf.raw["sensor"].get("gain") is not None
    same_units(mf.units, logs, f"{mf.source} and the logs", keys=("force",) if declared else ("position", "force"))
    if with_loop:
        require_loop_units(mf.units, mf.source, "the contact loop (--loop)")
    if filter_path is None:
        if k is not None and not converted:
            raise ParameterError("--force-constant converts a force in A or V to N; the model and the logs are in N")
        return mf, None
    from sysid.io.filter_file import load_filter_file

    ff = load_filter_file(filter_path)
    filt = ff.filter
    if k is not None and ff.units["force"] != "N":
        filt, converted = filter_in_newtons(filt, ff.units, k, ff.source), True
    units = {**ff.units, "force": "N"} if filt is not ff.filter else ff.units
    same_units(units, logs, f"{filter_path} and the logs")
    if k is not None and not converted:
        raise ParameterError("--force-constant converts a force in A or V to N; the model, the filter and the logs "
                             "are in N")
    return mf, filt


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def _fit_judgement(mf, band_hz) -> str | None:
    """How the fit's verdict relates to this band: it judged the filter around the mode only (MODEL.json
    ``reduced.heldout.band_hz``), so a warning over a wider band (the loop's) does not contradict it."""
    reduced = mf.raw.get("reduced") if isinstance(mf.raw, dict) else None
    judged = ((reduced or {}).get("heldout") or {}).get("band_hz")
    verdict = ((reduced or {}).get("quality") or {}).get("verdict")
    if not judged or verdict is None:
        return None
    lo, hi = judged
    if band_hz[0] >= lo and band_hz[1] <= hi:
        return None
    return (f"  the fit judged the filter {verdict} around the mode only ({lo:.4g}-{hi:.4g} Hz, MODEL.json "
            "reduced.heldout.band_hz); this band is wider, so what it finds beyond that does not contradict the fit")


def _reading_words(figures) -> str:
    """", the worse reading: ..." when the chain's split has more than one reading."""
    if len(figures.readings) < 2:
        return ""
    return ", the worse reading: " + min(figures.readings, key=lambda r: r.data_median).reading


def _data_words(figures) -> str:
    """The data's median with its noise ceiling, as a lower bound when within 20 % of it."""
    bound = "noise-limited: at least " if figures.noise_limited else ""
    return f"{bound}{figures.data_median:.3g} (noise ceiling {figures.ceiling_median:.3g})"


def _summary(r, mf, model, logs) -> None:
    from cli.fit_summary import split_lines

    lo, hi = r.band_hz
    est = r.estimator
    click.echo(f"Cancellation of {model} on {len(logs)} log(s), {r.n_trials} trial(s), "
               f"{r.filter.sample_rate_hz:g} Hz")
    click.echo(f"  band {lo:.4g}-{hi:.4g} Hz ({r.band_source}), {r.n_band_bins} bins")
    judged = _fit_judgement(mf, r.band_hz)
    if judged:
        click.echo(judged)
    click.echo(f"  data estimate: Welch H1 at {est.resolution_hz:.3g} Hz, {est.averages:.0f} averages over the "
               f"trials and their segments")
    click.echo(f"  attenuation |X|/|X - X_hat|                  min   median   at mode ({_fmt(r.structural_hz)} Hz)")
    click.echo(f"    the exported filter on the data  {r.data_min:9.3g} {r.data_median:8.3g} {_fmt(r.data_at_mode):>9}")
    click.echo(f"    noise ceiling of the data's estimate   {r.ceiling_median:8.3g}   (a perfect filter's median on "
               "these trials)")
    if r.noise_limited:
        click.echo(f"    noise-limited: at least {r.data_median:.3g} (within 20 % of the ceiling: more trials or a "
                   "coarser resolution would show more)")
    if r.model_median == r.model_median:  # not NaN: the file holds a full model
        click.echo(f"    model (the fitted full model)    {r.model_min:9.3g} {r.model_median:8.3g} "
                   f"{_fmt(r.model_at_mode):>9}")
    else:
        click.echo("    model: no full model (the data did not support two masses): not computed")
    for line in split_lines(mf.reduced_chain, mf.settled, r.band_hz, [(f.reading, f.data_median) for f in r.readings]):
        click.echo(line)
    fb = r.fit_band
    if fb is not None and not r.band_given:
        model_words = (f"; model min {fb.model_min:.3g}, median {fb.model_median:.3g}"
                       if fb.model_median == fb.model_median else "")
        click.echo(f"  fit band {fb.band_hz[0]:.4g}-{fb.band_hz[1]:.4g} Hz ({fb.source}), {fb.n_bins} bins: "
                   f"the exported filter on the data: min {fb.data_min:.3g}, median {_data_words(fb)}"
                   f"{_reading_words(fb)}{model_words}")
    s = r.stability
    if s is not None:
        click.echo(f"  contact loop at {s.rate_hz:g} Hz, delay {s.delay_samples}: largest stable lambda "
                   f"{s.lambda_max_standard:.3g} (standard, at {s.frequency_standard_hz:.4g} Hz) -> "
                   f"{s.lambda_max_cancellation:.3g} (cancellation, at {s.frequency_cancellation_hz:.4g} Hz), "
                   f"ratio {s.ratio:.3g}")
        for name, m in (("standard", s.margins_standard), ("cancellation", s.margins_cancellation)):
            click.echo(f"    at lambda = {m.lam:g}, {name}: gain margin {m.gain_margin:.3g}, phase margin "
                       f"{_fmt(m.phase_margin_deg)} deg at {_fmt(m.crossover_hz)} Hz")
    for w in r.warnings:
        click.echo(f"warning: {w}", err=True)
