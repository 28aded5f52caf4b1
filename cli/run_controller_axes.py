"""``teleid run-controller --testbed 3-axis``: the N-axis teleoperator at the oblique wall.

The compensators ``standard``, ``cancellation`` (the coupled filter: FILTER.json's ``state_space``
from ``--filter``, by default the testbed's true structural modes) and ``per-axis`` (the same
filter's diagonal alone: N one-axis filters, the coupling ignored). With ``--sweep`` each one's
largest stable gain is simulated (the grid, then its bracket narrowed) and predicted by the
generalised Nyquist criterion on det(I + lambda L), printed beside each axis's one-axis prediction,
so that one sees where the per-axis checks mislead.
"""

from __future__ import annotations

import math

import click

from cli.common import command_line, progress_bar

# The one-axis compensators' tunings and outputs that an N-axis study has no use for.
_ONE_AXIS_ONLY = {"delay_text": "--delay-sweep", "damping": "--damping", "command_cutoff": "--command-cutoff",
                  "force_cutoff": "--force-cutoff", "transparency_lambda": "--transparency-lambda",
                  "trace_path": "-o/--output", "plot_path": "--plot"}


def run_axes_controller(ctx: click.Context, names: tuple[str, ...], gains: dict | None, sweep) -> None:
    """The run-controller command's work for an N-axis testbed: ``ctx.params`` are its options, ``names``,
    ``gains`` and ``sweep`` the compensators, single-run gains and gain grid it parsed."""
    from dataclasses import replace

    from sysid.io.atomic import check_outputs
    from sysid.io.coupled_testbed_file import load_coupled_testbed
    from sysid.teleoperation.coupled_study import AxesStudyRequest, run_axes_study
    from sysid.teleoperation.scenarios import ContactScenario

    p = ctx.params
    given = [flag for key, flag in _ONE_AXIS_ONLY.items()
             if ctx.get_parameter_source(key) not in (None, click.core.ParameterSource.DEFAULT)]
    if given:
        raise click.UsageError(f"{', '.join(given)}: not available on an N-axis testbed (its compensators are "
                               "standard, cancellation, per-axis; its results a summary and --json)")
    check_outputs([p["json_path"]], force=p["force"])
    tb = load_coupled_testbed(p["testbed_path"])
    fs = tb.loop.rate_hz
    delay = int(round(p["comm_delay_ms"] * fs / 1e3))
    if abs(1e3 * delay / fs - p["comm_delay_ms"]) > 1e-9 * max(p["comm_delay_ms"], 1.0):
        click.echo(f"note: communication delay {p['comm_delay_ms']:g} ms is {p['comm_delay_ms'] * fs / 1e3:g} ticks at "
                   f"{fs:g} Hz: simulated and predicted as {delay} whole ticks ({1e3 * delay / fs:g} ms)")
    tb = replace(tb, loop=replace(tb.loop, comm_delay_samples=delay))
    bilateral = p["wall"] == "bilateral"
    duration = 3.0 if p["duration"] is None else p["duration"]
    scenario = ContactScenario(approach_speed_m_s=p["approach_speed"], press_depth_m=p["press_depth"],
                               duration_s=duration, **({"start_gap_m": 1e-6} if bilateral else {}))
    scenario.check(for_criterion=sweep is not None)
    cancel, how = _coupled_filter(p["filter_path"], tb, names)
    if cancel is not None:
        click.echo(f"cancellation filter: {how}")
    request = AxesStudyRequest(compensators=names, gains=gains, sweep=sweep, mu=p["mu"], scenario=scenario,
                               bilateral=bilateral, seed=p["seed"])
    if sweep is None and gains is None:
        request = replace(request, gains=_paper_gains(tb, request, cancel))
    batches = 1 if sweep is None else 1 + request.refine
    runs = len(names) * (1 if sweep is None else len(sweep))
    with progress_bar(batches * int(round(duration * fs)), f"simulating {runs} run(s) of {duration:g} s on "
                      f"{tb.n_axes} axes") as bar:
        result = run_axes_study(tb, request, cancel=cancel, filter_description=how, progress=bar.update)
    _echo(result)
    if p["json_path"] is not None:
        from sysid import __version__
        from sysid.io.axes_study_file import write_axes_study

        provenance = {"tool_version": __version__, "command": command_line(), "testbed": str(p["testbed_path"])}
        write_axes_study(p["json_path"], result, provenance=provenance, force=p["force"])
        click.echo(f"results: {p['json_path']}")


def _coupled_filter(filter_path, tb, names):
    """The coupled filter the compensators need (the file's, or the default from the testbed's truth), or None."""
    from sysid.errors import InputError, ParameterError

    if all(nm == "standard" for nm in names):
        if filter_path is not None:
            raise ParameterError("--filter given but neither cancellation nor per-axis is among --compensators")
        return None, ""
    if filter_path is None:
        from sysid.cancellation.coupled_filter import default_coupled_filter

        filt, how = default_coupled_filter(tb)
        return filt.system, how
    from sysid.io.coupled_filter_file import load_coupled_filter

    filt = load_coupled_filter(filter_path)
    fs = tb.loop.rate_hz
    if abs(filt.sample_rate_hz - fs) > 1e-9 * fs:
        raise InputError(f"{filter_path}: sample_rate_hz = {filt.sample_rate_hz} differs from the loop rate {fs} Hz")
    if filt.n_axes != tb.n_axes:
        raise InputError(f"{filter_path}: a filter of {filt.n_axes} axes for testbed {tb.name!r} of {tb.n_axes}")
    return filt.system, str(filter_path)


def _paper_gains(tb, request, cancel) -> dict[str, float]:
    """The paper's Fig. 12 comparison: the standard loop at its predicted limit rounded down, the others
    at three times that."""
    from sysid.teleoperation.coupled_nyquist import coupled_limit

    limit = coupled_limit(tb, mu=request.mu).coupled.lambda_max
    base = math.floor(limit) if math.isfinite(limit) and limit >= 1 else 1.0
    return {nm: float(base if nm == "standard" else 3 * base) for nm in request.compensators}


def _fmt(v, spec: str = ".3g") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _echo(result) -> None:
    tb = result.testbed
    normal = ", ".join(f"{v:.3f}" for v in tb.environment.normal)
    click.echo(f"testbed {tb.name!r}: {tb.n_axes} axes, coupling {result.coupling_db:.1f} dB, wall normal ({normal})")
    if result.sweep is not None:
        _echo_sweep(result)
    else:
        _echo_runs(result)
    click.echo("predicted: the generalised Nyquist criterion on det(I + lambda L(z)), the N-axis loop; per axis: each "
               "axis alone in its loop, the others still (the wall as that axis alone meets it)")


def _per_axis_text(limit) -> str:
    return ", ".join(_fmt(p.lambda_max) for p in limit.per_axis)


def _echo_sweep(result) -> None:
    sw = result.sweep
    click.echo(f"{'compensator':<14}{'simulated':>10}{'predicted':>11}{'sim/pred':>10}{'x standard':>12}"
               f"  {'per axis, predicted':<26}{'best off by':>12}  first unstable run")
    std = sw.lambda_max.get("standard")
    for nm in result.names:
        s, pred = sw.lambda_max[nm], result.predicted[nm]
        p = pred.coupled.lambda_max
        mark = "+" if sw.censored[nm] else ""
        ratio = s / std if std is not None and math.isfinite(std) and math.isfinite(s) else None
        off = min((abs(q.lambda_max / s - 1) for q in pred.per_axis), default=math.nan) if math.isfinite(s) else None
        fl = sw.failure.get(nm)
        how = f"  {fl.lam:.3g}: {fl.mode} at {fl.frequency_hz:.0f} Hz" if fl is not None else ""
        click.echo(f"{nm:<14}{_fmt(s):>9}{mark:1}{_fmt(p):>11}{_fmt(s / p if p else None, '.2f'):>10}"
                   f"{_fmt(ratio, '.1f'):>12}  {_per_axis_text(pred):<26}{_fmt(off, '.0%'):>12}{how}")
    if any(sw.censored.values()):
        click.echo("+ stable over the whole sweep: the limit lies above HI")


def _echo_runs(result) -> None:
    v, tr = result.verdict, result.trace
    if v is None:
        sc = result.request.scenario
        click.echo(f"--duration {sc.duration_s} s ends before the criterion's window (hold from "
                   f"{sc.hold_start_s:.2f} s + 1.0 s): no stability verdict")
        return
    for i, nm in enumerate(result.names):
        pred = result.predicted[nm]
        click.echo(f"{nm:<14} lambda={tr.lam[i]:g}: {'stable' if v.stable[i] else 'UNSTABLE'} (max gap "
                   f"{v.max_gap_m[i] * 1e6:.1f} um, oscillation {v.oscillation_rms_m[i] * 1e6:.2f} um rms; predicted "
                   f"limit {_fmt(pred.coupled.lambda_max)}, per axis {_per_axis_text(pred)})")
