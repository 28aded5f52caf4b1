"""``teleid fit``: ETFE of force -> position logs and fits of the full and the reduced master model."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import click

from .common import (
    TestbedSource,
    command_line,
    echo_notes,
    force_option,
    log_options,
    plot_option,
    read_logs,
    working,
)

# sysid.io.recording.FOREIGN_*_UNITS, spelt out so `teleid fit --help` imports no numpy.


@click.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--output", "out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              metavar="MODEL.json",
              help="MODEL.json to write.")
@click.option("--smooth", type=click.IntRange(min=1), default=5, show_default=True,
              help="Boxcar width of the ETFE smoothing [bins].")
@click.option("--estimator", type=click.Choice(["auto", "etfe", "h1"]), default="auto", show_default=True,
              help="etfe: the paper's mean of DFT ratios; h1: cross- over auto-spectrum; auto: etfe when every "
                   "trial plays the same force, else h1.")
@click.option("--log-smooth", is_flag=True, help="Smooth over a constant relative bandwidth (SMOOTH % of f).")
@click.option("--band", "band_hz", type=(float, float), default=None, metavar="LO HI",
              help="Fit band of the reduced model [Hz] (default: around the structural mode).")
@click.option("--full-band", "full_band_hz", type=(float, float), default=None, metavar="LO HI",
              help="Fit band of the full model [Hz] (default: every trustworthy bin).")
@click.option("--loop", "loop_path", type=TestbedSource(), default=None, metavar="LOOP.json|NAME",
              help="Loop file (slave, environment, loop) or a bundled testbed's name (default, backlash, "
                   "realistic): tune the reduced model for the largest worst-case stable force gain.")
@click.option("--prewarp-hz", "prewarp_hz", type=float, default=None,
              help="With --loop: tune for the filter `teleid export --prewarp-hz` will make [Hz].")
@click.option("--model", "which", type=click.Choice(["full", "reduced", "both"]), default="both", show_default=True)
@log_options
@click.option("--delay/--no-delay", default=None,
              help="Always fit a pure time delay (measurement latency), or never (default: when the phase shows one).")
@click.option("--detrend", is_flag=True, help="Remove each record's mean force and output first (offsets).")
@click.option("--intersample", type=click.Choice(["zoh", "bl"]), default=None,
              help="Force between samples: zoh = held by a DAC, bl = band-limited (default: chosen from the data).")
@click.option("--etfe-out", "etfe_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the ETFE (f, complex response, magnitude, phase, uncertainty) as HDF5.")
@plot_option("Write the paper's Fig. 10 (png, pdf or svg, from the extension).")
@force_option
def fit(logs, out, smooth, estimator, log_smooth, band_hz, full_band_hz, loop_path, prewarp_hz, which, log_read,
        delay, detrend, intersample, etfe_path, plot_path, force):
    """Estimate the master's frequency response from LOG files and fit its models (paper Sec. 5).

    The ETFE is the paper's: per trial DFT(position)/DFT(force), averaged in the complex domain,
    magnitude and phase smoothed by a boxcar, with the record's end-point leakage removed. The full
    model (Fig. 7a) and the reduced cancellation model (Eq. 7) are fitted to it.
    """
    from sysid.checks import check_prewarp
    from sysid.errors import FitError, InputError
    from sysid.identification.etfe import etfe_from_recording, thin_response
    from sysid.identification.identify import identify
    from sysid.io.atomic import check_outputs, write_json_atomic
    from sysid.io.model_file import LoopSpec, model_document, units_for_log
    from sysid.io.provenance import provenance

    check_outputs([out, etfe_path, plot_path], force=force)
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
    rec = read_logs(logs, log_read)
    options = {"smooth": smooth, "estimator": estimator, "log_smooth": log_smooth, "detrend": detrend}
    with working("estimating the frequency response"):
        fr = etfe_from_recording(rec, **options, **({} if intersample is None else {"intersample": intersample}))
    where = ", ".join(str(p) for p in logs)
    if fr.n_trials * fr.smooth_bins < 2:
        raise InputError(
            f"{where}: too few records to average: {fr.n_trials} trial(s) of a non-periodic excitation with "
            f"--smooth {fr.smooth_bins} leave no spread to estimate (record at least 2 trials or smooth)"
        )

    # The fits see at most ~2000 log-spaced bin groups (the same bins for records up to that many
    # kept bins): their cost does not grow with the record's length. --etfe-out, --plot: all bins.
    fit_fr = thin_response(fr)
    step = "fitting the models" + ("" if testbed is None else ", then tuning for the loop")
    try:
        with working(step):  # seconds; the loop's tuning adds several more
            result = identify(fit_fr, model=which, band_hz=band_hz, full_band_hz=full_band_hz, delay=delay,
                              intersample=intersample)
            full, reduced, choice = result.full, result.reduced, result.intersample
            if reduced is not None and testbed is not None:
                if not full.structure_supported:
                    raise FitError(f"--loop needs a full model whose structure the data support: {full.message}")
                from sysid.cancellation.loop_tuning import tune_reduced_for_loop

                reduced = tune_reduced_for_loop(reduced, full, testbed, testbed_path=str(loop_path),
                                                prewarp_hz=prewarp_hz)
    except FitError as exc:  # name the logs the data came from
        raise FitError(f"{where}: {exc}") from None
    if choice.intersample != fr.intersample:
        fr = replace(fr, intersample=choice.intersample)

    prov = provenance(command_line(), inputs=[str(p) for p in logs],
                      options={**options, "band_hz": band_hz, "full_band_hz": full_band_hz,
                               "loop": None if loop_path is None else str(loop_path), "model": which,
                               "delay": delay, "intersample": fr.intersample,
                               "intersample_reason": choice.reason, "input": log_read["input_name"],
                               "output": log_read["output_name"], "output_kind": rec.output_kind,
                               "rate_hz": log_read["rate_hz"]})
    loop = None if testbed is None else LoopSpec(testbed.loop.rate_hz, testbed.loop.delay_samples)
    doc = model_document(fr, full, reduced, write_full=which in ("full", "both"), loop=loop, provenance=prov,
                         units=units_for_log(rec.position_unit, rec.force_unit))
    if etfe_path is not None:
        from sysid.io.etfe_file import write_etfe

        write_etfe(etfe_path, fr, attrs={"tool_version": doc["provenance"]["tool_version"],
                                         "command": doc["provenance"]["command"]}, force=force)
    write_json_atomic(out, doc, force=force)
    if plot_path is not None:
        with working(f"drawing {plot_path}"):  # every bin of a long log
            _plot(plot_path, fr, full, reduced, rec)
    click.echo(summary(fr, full, reduced, choice, doc["units"], out, etfe_path, plot_path))
    for text in _warnings(full, reduced, which):
        click.echo(f"warning: {text}", err=True)


def _plot(plot_path, fr, full, reduced, rec) -> None:
    """Fig. 10: the ETFE with the fitted models and their bands, written to ``plot_path``."""
    import numpy as np

    from sysid import plots
    from sysid.identification.sampled_models import measured_response

    # models on their own dense log grid, so a lightly damped peak is drawn, not sampled at the bins
    grid = np.geomspace(fr.f_hz[0], fr.f_hz[-1], 800)
    curves = []
    if full.model is not None:
        curves.append(plots.ModelCurve("full model", grid, measured_response(
            full.model, grid, fr.sample_rate_hz, chain=full.chain, output_kind=fr.output_kind,
            intersample=fr.intersample), supported=bool(full.supported), reason=full.message))
    if reduced is not None:
        curves.append(plots.ModelCurve("reduced (cancellation) model", grid, measured_response(
            reduced.model, grid, fr.sample_rate_hz, chain=reduced.chain, output_kind=fr.output_kind,
            intersample=fr.intersample, method=reduced.filter_method)))
    bands = [("full-model fit band", full.band_hz)] if full.model is not None else []
    if reduced is not None:
        bands.append(("reduced-model fit band", reduced.band_hz))
    plots.save(plots.fit_plot(fr, curves, units=(rec.position_unit, rec.force_unit), bands=bands), plot_path)


VERDICT_WORDS = {"good": "GOOD", "poor": "POOR (use with care)", "unsupported": "UNSUPPORTED"}


def _chain_words(chain, delay_sd, pole_sd, detected, units) -> str:
    t = units.get("time", "s")
    parts = []
    if chain.delay_s > 0:
        sd = f" +- {delay_sd * 1e3:.2g}" if delay_sd is not None else ""
        parts.append(f"delay {chain.delay_s * 1e3:.4g}{sd} m{t}{' (detected from the phase)' if detected else ''}")
    if chain.drive_pole_hz is not None:
        sd = f" +- {pole_sd:.2g}" if pole_sd is not None else ""
        parts.append(f"drive pole {chain.drive_pole_hz:.4g}{sd} Hz")
    if chain.highpass_hz is not None:
        parts.append(f"sensor high-pass {chain.highpass_hz:.3g} Hz (order {chain.highpass_order})")
    if chain.lowpass_hz is not None:
        parts.append(f"sensor low-pass {chain.lowpass_hz:.3g} Hz (order {chain.lowpass_order})")
    return "; ".join(parts) if parts else "no delay, drive pole or sensor filter"


def _warnings(full, reduced, which) -> list[str]:
    out = []
    if reduced is not None:
        out += [n for n in reduced.notes if "sign rule" in n]
        if reduced.verdict in ("poor", "unsupported"):
            out.append(f"the reduced model is {reduced.verdict}: {reduced.quality.reason}")
    if which in ("full", "both") and full.model is not None and full.verdict == "poor":
        out.append(f"the full model is poor: {full.quality.reason}")
    return out


def summary(fr, full, reduced, intersample, units, out, etfe_path, plot_path) -> str:
    """The terminal summary: the ETFE, the intersample choice, each model with its band, chain,
    1-sigma uncertainties in the log's units and verdict in words."""
    periods = f" (periods of {fr.period_samples} samples)" if fr.period_samples else ""
    lines = [
        f"ETFE: {fr.n_trials} record(s){periods}, "
        f"{fr.f_hz.size} bins {fr.f_hz[0]:.3g}-{fr.f_hz[-1]:.4g} Hz at {fr.sample_rate_hz:g} Hz, "
        f"{fr.estimator}, smooth {fr.smooth_bins}{' (log)' if fr.log_smooth else ''}, leakage: {fr.leakage}",
        f"intersample: {intersample.intersample} ({intersample.reason})",
    ]
    if full.model is not None:
        p, u = full.model.parameters(), full.uncertainties
        sds = full.resonance_uncertainties_hz or (None,) * len(full.resonances_hz)
        modes = ", ".join(f"{f:.4g}{'' if s is None else f' +- {s:.2g}'} Hz (zeta {z:.3f})"
                          for f, s, z in zip(full.resonances_hz, sds, full.damping_ratios, strict=True))
        lines.append(f"full model {full.band_hz[0]:.3g}-{full.band_hz[1]:.4g} Hz: modes {modes}; "
                     f"nrmse {full.nrmse:.3f}; " + _quality_words(full.quality))
        lines.append("  chain: " + _chain_words(full.chain, full.delay_uncertainty_s, full.drive_pole_uncertainty_hz,
                                                full.delay_detected, units))
        unit = {"motor_mass": "mass", "handle_mass": "mass", "transmission_stiffness": "stiffness",
                "user_stiffness": "stiffness", "transmission_damping": "damping", "user_damping": "damping"}
        for k in p:
            lines.append(f"  {k:24s} {p[k]:12.5g} +- {u[k]:.2g} {units.get(unit[k], '')}")
    else:
        lines.append(f"full model: not fitted — {full.message}")
    if reduced is not None:
        m, u = reduced.model, reduced.uncertainties
        res_sd = "" if reduced.resonance_uncertainty_hz is None else f" +- {reduced.resonance_uncertainty_hz:.2g}"
        lines.append(f"reduced model {reduced.band_hz[0]:.3g}-{reduced.band_hz[1]:.4g} Hz ({reduced.band_reason}): "
                     f"resonance {m.resonance_hz:.4g}{res_sd} Hz, zeta {m.damping_ratio:.3g}; "
                     f"nrmse {reduced.nrmse:.3f}, max Re(Ghat/Gf) {reduced.max_re_ratio:.3f}; "
                     + _quality_words(reduced.quality))
        lines.append(f"  m = {m.mass:.5g} +- {u['mass']:.2g} {units['mass']}, "
                     f"b = {m.damping:.5g} +- {u['damping']:.2g} {units['damping']}, "
                     f"k = {m.stiffness:.5g} +- {u['stiffness']:.2g} {units['stiffness']}")
        lines.append("  chain: " + _chain_words(reduced.chain, reduced.delay_uncertainty_s,
                                                reduced.drive_pole_uncertainty_hz, reduced.delay_detected, units))
        t = reduced.tuned_for_loop
        if t:
            lines.append(f"  tuned for {t['testbed']}: worst-case lambda_max {t['lambda_max_worst']:.3g} over "
                         f"{t['grip_set']['n_grips']} grips (band fit {t['lambda_max_worst_band_fit']:.3g}, "
                         f"no cancellation {t['lambda_max_worst_uncompensated']:.3g}); "
                         f"nominal {t['lambda_max_nominal']:.3g}")
            s = t["sign_rule"]
            if not s["imposed"] and s["lambda_max_worst_sign_safe"] is not None:
                lines.append(f"  Eq. 6 sign rule not imposed (max Re(Ghat/Gf) {s['max_re_ratio_nominal']:.2f}); "
                             f"the sign-safe optimum reaches worst case {s['lambda_max_worst_sign_safe']:.3g}")
    lines.append(f"wrote {out}" + "".join(f", {p}" for p in (etfe_path, plot_path) if p is not None))
    return "\n".join(lines)


def _quality_words(quality) -> str:
    if quality is None:
        return "no verdict"
    return f"verdict {VERDICT_WORDS[quality.verdict]}: {quality.reason}"
