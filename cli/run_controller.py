"""``teleid run-controller``: the position-force teleoperator at hard contact (paper Sec. 6, Fig. 12)."""

from __future__ import annotations

from pathlib import Path

import click

from cli.common import (
    TestbedSource,
    command_line,
    force_constant_option,
    force_option,
    plot_option,
    progress_bar,
    working,
)
from sysid.teleoperation.compensators import COMPENSATORS

# sysid.teleoperation.compensators imports no numpy, so the help text costs nothing at import time.
COMPENSATOR_HELP = ", ".join(COMPENSATORS)


def _parse_compensators(text: str, known: tuple[str, ...] = COMPENSATORS) -> tuple[str, ...]:
    from sysid.errors import ParameterError

    if text == "all":
        return known
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    if not names:
        raise ParameterError("--compensators is empty; give a comma-separated list of " + ", ".join(known))
    for nm in names:
        if nm not in known:
            raise ParameterError(f"--compensators: {nm!r} is not one of {', '.join(known)}")
    if len(set(names)) != len(names):
        raise ParameterError(f"--compensators names a compensator twice ({text})")
    return names


def _parse_grid(text: str, option: str, *, zero: bool, example: str) -> tuple[float, ...]:
    """``LO:HI:STEP`` -> the grid LO, LO + STEP, ... <= HI (at most 2000 values; LO > 0, or >= 0 with
    ``zero``)."""
    import math

    from sysid.errors import ParameterError

    parts = text.split(":")
    try:
        lo, hi, step = (float(p) for p in parts)
    except ValueError:
        raise ParameterError(f"{option} {text!r} must be LO:HI:STEP, three numbers (e.g. {example})") from None
    if not all(math.isfinite(v) for v in (lo, hi, step)):
        raise ParameterError(f"{option} {text!r}: LO, HI and STEP must be finite")
    if lo < 0 or (lo == 0 and not zero) or hi < lo or step <= 0:
        raise ParameterError(f"{option} {text!r}: need {'0 <= LO' if zero else '0 < LO'} <= HI and STEP > 0")
    n = int(math.floor((hi - lo) / step + 1e-9)) + 1
    if n > 2000:
        raise ParameterError(f"{option} {text!r} has {n} values; the limit is 2000")
    return tuple(lo + step * i for i in range(n))


def _parse_lambdas(text: str, names) -> dict:
    """``NAME=L,...`` -> {name: gain}: every compensator run named once, each gain positive."""
    import math

    from sysid.errors import ParameterError

    out = {}
    for part in (s.strip() for s in text.split(",") if s.strip()):
        name, sep, value = part.partition("=")
        name = name.strip()
        try:
            gain = float(value) if sep else float("nan")
        except ValueError:
            gain = float("nan")
        if not (math.isfinite(gain) and gain > 0):
            raise ParameterError(f"--lambdas: {part!r} must be NAME=GAIN with a positive gain")
        if name not in names:
            raise ParameterError(f"--lambdas: {name!r} is not among the compensators run ({', '.join(names)})")
        if name in out:
            raise ParameterError(f"--lambdas names {name!r} twice")
        out[name] = gain
    missing = [nm for nm in names if nm not in out]
    if missing:
        raise ParameterError(f"--lambdas gives no gain for {', '.join(missing)} (or choose --compensators)")
    return out


def _filter_in_newtons(filter_path, k):
    """FILTER.json's filter from N to m, the simulator's units: converted by the force constant when
    its force is in A or V, else refused naming both units."""
    from sysid.errors import ParameterError
    from sysid.io.filter_file import load_filter_file
    from sysid.io.units import filter_in_newtons, require_loop_units

    ff = load_filter_file(filter_path)
    units, filt = ff.units, ff.filter
    if k is not None:
        if units["force"] == "N":
            raise ParameterError(f"--force-constant converts a filter whose force is in A or V; {filter_path} is in N")
        filt = filter_in_newtons(filt, units, k, ff.source)
        click.echo(f"note: {filter_path}: the filter's input in {units['force']} is taken in N with the force "
                   f"constant {k.text(units['force'])}", err=True)
        units = {**units, "force": "N"}
    require_loop_units(units, str(filter_path), "the simulated loop's force command")
    return filt


def _cancellation(filter_path, testbed, names, force_constant=None):
    """The :class:`~sysid.teleoperation.controller_study.CancellationFilter` the compensators need:
    the file's, or the default from the testbed's truth; None when none cancels."""
    from sysid.errors import InputError, ParameterError
    from sysid.teleoperation.controller_study import CancellationFilter

    if not any(nm.startswith("cancellation") for nm in names):
        if filter_path is not None:
            raise ParameterError("--filter given but 'cancellation' is not among --compensators")
        return None
    if filter_path is None:
        from sysid.cancellation.filter_design import default_cancellation_filter

        ba, desc = default_cancellation_filter(testbed)
        return CancellationFilter(ba, desc)
    filt = _filter_in_newtons(filter_path, force_constant)
    fs = testbed.loop.rate_hz
    if abs(filt.sample_rate_hz - fs) > 1e-9 * fs:
        raise InputError(f"{filter_path}: sample_rate_hz = {filt.sample_rate_hz} differs from the loop rate {fs} Hz")
    return CancellationFilter((filt.b, filt.a), str(filter_path), reduced=filt.reduced, source=str(filter_path))


@click.command("run-controller")
@click.option("--testbed", "testbed_path", type=TestbedSource(), metavar="TESTBED.json|NAME",
              help="Testbed file (e.g. from `teleid testbed`) or a bundled testbed's name: default, backlash, "
                   "realistic (default: default), or the N-axis 3-axis, 3-axis-strong (compensators standard, "
                   "cancellation: the coupled filter, per-axis: its diagonal alone; limits predicted by the "
                   "generalised Nyquist criterion, beside each axis's one-axis prediction).")
@click.option("--filter", "filter_path", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              metavar="FILTER.json",
              help="Cancellation filter FILTER.json from `teleid export`.")
@force_constant_option("The drive's force constant for a --filter whose input is a current (A) or a voltage (V), "
                       "e.g. '2.5 N/A' (a filter in other units is refused).")
@click.option("--compensators", default="all", show_default=True, metavar="NAME,...",
              help="Comma-separated list of: " + COMPENSATOR_HELP + " (all: every one).")
@click.option("--lambda", "lam", type=click.FloatRange(min=0, min_open=True), metavar="L",
              help="One run per compensator at this force-feedback gain.")
@click.option("--lambdas", "lambdas_text", metavar="NAME=L,...",
              help="One run per compensator, each at its own gain (e.g. standard=5,cancellation=15). Without "
                   "--lambda, --lambdas or --sweep: the standard at its predicted limit rounded down, every "
                   "other compensator at three times that (the paper's Fig. 12).")
@click.option("--sweep", "sweep_text", metavar="LO:HI:STEP",
              help="Gains LO, LO + STEP, ... up to HI: find each compensator's largest stable gain.")
@click.option("--comm-delay-ms", "comm_delay_ms", type=click.FloatRange(min=0), default=0.0, show_default=True,
              help="Communication delay each way between master and slave [ms], in whole servo ticks (a note "
                   "says when it is rounded); in the simulation and in the predicted limits.")
@click.option("--delay-sweep", "delay_text", metavar="LO:HI:STEP",
              help="Communication delays [ms]: each compensator's largest stable gain at each, over --sweep's "
                   "gains (JSON lambda_max_vs_delay, predicted_lambda_max_vs_delay; a panel of --plot).")
@click.option("--mu", type=click.FloatRange(min=0, min_open=True), default=1.0, show_default=True,
              help="Position scale.")
@click.option("--duration", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Seconds simulated per run (default 2; 3 on an N-axis testbed, where 2 s runs call the coupled "
                   "cancellation's slowly decaying gains near its limit unstable).")
@click.option("--approach-speed", type=click.FloatRange(min=0, min_open=True), default=0.03, show_default=True,
              help="m/s of the hand's intended path toward the wall.")
@click.option("--press-depth", type=click.FloatRange(min=0, min_open=True), default=0.02, show_default=True,
              help="m beyond the wall where the hand's intended path stops (press and hold).")
@click.option("--wall", type=click.Choice(["unilateral", "bilateral"]), default="unilateral", show_default=True,
              help="unilateral: the wall only pushes (contact can be lost); bilateral: it also pulls, the "
                   "linear plant of the predicted limits (the slave then starts on the wall).")
@click.option("--damping", type=click.FloatRange(min=0, min_open=True), default=None, metavar="B",
              help="N s/m of local damping for the damping compensator (default 5).")
@click.option("--command-cutoff", type=click.FloatRange(min=0, min_open=True), default=None, metavar="HZ",
              help="Hz, low-pass of the command filter (default 60).")
@click.option("--force-cutoff", type=click.FloatRange(min=0, min_open=True), default=None, metavar="HZ",
              help="Hz, low-pass of the force filter (default 60).")
@click.option("--transparency-lambda", type=click.FloatRange(min=0, min_open=True), default=4.0,
              show_default=True, help="The common gain of the transparency table.")
@click.option("--price/--no-price", default=True, show_default=True,
              help="Measure and report the price at contact and the transparency (printed, and in --json); "
                   "--no-price saves their runs (about 2 s).")
@click.option("--seed", type=int, default=1, show_default=True, help="Seed of sensor and actuator noise.")
@click.option("-o", "--output", "output_path", type=click.Path(dir_okay=False, path_type=Path),
              metavar="RESULTS.json",
              help="The main output: the results (the printed report: limits, verdicts, the price) as JSON, as "
                   "--json writes them. A name ending in .h5 is the trace, the old meaning of -o (use --trace).")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), metavar="RESULTS.json",
              help="The results as JSON (the same file as -o).")
@click.option("--trace", "trace_path", type=click.Path(dir_okay=False, path_type=Path), metavar="TRACE.h5",
              help="Single runs: every run's signals, tick by tick, as HDF5.")
@plot_option("Fig. 12 (single runs): slave position at contact, each compensator at its gain; with --sweep: "
             "the stable gains, predicted beside simulated, the transparency and, with --delay-sweep, the "
             "stable gain against the delay (png, pdf or svg).")
@force_option
def run_controller(testbed_path, filter_path, force_constant, compensators, lam, lambdas_text, sweep_text,
                   comm_delay_ms, delay_text,
                   mu, duration, approach_speed, press_depth, wall, damping, command_cutoff, force_cutoff,
                   transparency_lambda, price, seed, output_path, json_path, trace_path, plot_path, force):
    """Run the teleoperator at hard contact with each compensator.

    Single runs (--lambda, --lambdas, or the default gains): one run per compensator (trace, Fig. 12).
    With --sweep: the largest stable gain of each, found by simulation (criterion in the JSON) and
    predicted from the linear loop; with --delay-sweep, at each communication delay.
    """
    from sysid.io.atomic import check_outputs
    from sysid.io.testbed_file import load_testbed
    from sysid.teleoperation.compensators import (
        DEFAULT_COMMAND_CUTOFF_HZ,
        DEFAULT_DAMPING_NS_PER_M,
        DEFAULT_FORCE_CUTOFF_HZ,
    )
    from sysid.teleoperation.controller_study import StudyRequest, Tunings, run_study, study_ticks
    from sysid.teleoperation.scenarios import ContactScenario

    json_path, trace_path = _outputs(output_path, json_path, trace_path)
    if sum(v is not None for v in (lam, lambdas_text, sweep_text)) > 1:
        raise click.UsageError("give at most one of --lambda L, --lambdas NAME=L,... and --sweep LO:HI:STEP")
    if sweep_text is not None and trace_path is not None:
        raise click.UsageError("--trace (TRACE.h5) goes with single runs, not with --sweep")
    if delay_text is not None and sweep_text is None:
        raise click.UsageError("--delay-sweep needs --sweep LO:HI:STEP: the gains to try at each delay")
    from sysid.io.coupled_testbed_file import is_coupled_source

    axes = is_coupled_source(testbed_path)
    if axes:
        from sysid.teleoperation.coupled_loop import AXES_COMPENSATORS
    names = _parse_compensators(compensators, AXES_COMPENSATORS if axes else COMPENSATORS)
    gains = _parse_lambdas(lambdas_text, names) if lambdas_text is not None else None
    if lam is not None:
        gains = {nm: lam for nm in names}
    sweep = _parse_grid(sweep_text, "--sweep", zero=False, example="1:40:1") if sweep_text is not None else None
    if axes:
        from cli.run_controller_axes import run_axes_controller

        run_axes_controller(click.get_current_context(), names, gains, sweep)
        return
    duration = 2.0 if duration is None else duration
    delays = _parse_grid(delay_text, "--delay-sweep", zero=True, example="0:20:5") if delay_text is not None else None
    check_outputs([trace_path, json_path, plot_path], force=force)
    testbed = load_testbed(testbed_path)
    bilateral = wall == "bilateral"
    scenario = ContactScenario(approach_speed_m_s=approach_speed, press_depth_m=press_depth, duration_s=duration,
                               **({"start_gap_m": 1e-6} if bilateral else {}))
    # A sweep needs the criterion's window; a single run may be shorter (then it has no verdict).
    scenario.check(for_criterion=sweep is not None)
    tunings = Tunings(damping_ns_per_m=damping or DEFAULT_DAMPING_NS_PER_M,
                      command_cutoff_hz=command_cutoff or DEFAULT_COMMAND_CUTOFF_HZ,
                      force_cutoff_hz=force_cutoff or DEFAULT_FORCE_CUTOFF_HZ)
    request = StudyRequest(compensators=names, gains=gains, sweep=sweep, delay_sweep_ms=delays,
                           comm_delay_ms=comm_delay_ms, mu=mu, scenario=scenario, bilateral=bilateral, tunings=tunings,
                           transparency_lambda=transparency_lambda, seed=seed,
                           measure_transparency=price)
    if force_constant is not None and filter_path is None:
        raise click.UsageError("--force-constant converts --filter's input; it needs --filter")
    cancellation = _cancellation(filter_path, testbed, names, force_constant)
    if cancellation is not None:
        click.echo(f"cancellation filter: {cancellation.description}")
    runs = len(names) * (1 if sweep is None else len(sweep))
    with progress_bar(study_ticks(testbed, request, cancellation=cancellation),
                      f"simulating {runs} run(s) of {duration:g} s") as bar:
        result = run_study(testbed, request, cancellation=cancellation, progress=bar.update)
    for text in result.notes:
        click.echo(f"note: {text}")
    for text in result.warnings:
        click.echo(f"warning: {text}", err=True)
    _echo_summary(result)
    if trace_path is not None:
        from sysid import __version__
        from sysid.io.trace_file import write_trace

        write_trace(trace_path, result.trace, attrs={"command": command_line(), "tool_version": __version__,
                                                    "lambda": float(result.trace.lam[0]), "mu": mu}, force=force)
        click.echo(f"trace: {trace_path}")
    if plot_path is not None:
        from sysid import plots

        with working(f"drawing {plot_path}"):
            fig = plots.contact_plot(result.trace, names) if sweep is None else plots.sweep_plot(result)
            plots.save(fig, plot_path)
        click.echo(f"plot: {plot_path}")
    if json_path is not None:
        from sysid import __version__
        from sysid.io.study_file import write_study

        provenance = {"tool_version": __version__, "command": command_line(),
                      "testbed": str(testbed_path) if testbed_path else "default"}
        write_study(json_path, result, provenance=provenance, force=force)
        click.echo(f"results: {json_path}")


def _outputs(output_path, json_path, trace_path):
    """(results JSON, trace) of ``-o``, ``--json`` and ``--trace``: ``-o`` is the results JSON, and an
    HDF5 name (``-o NAME.h5``) the trace, the old meaning of ``-o``, which keeps working."""
    if output_path is not None and output_path.suffix.lower() in (".h5", ".hdf5"):
        if trace_path is not None:
            raise click.UsageError(f"-o {output_path} is the old spelling of --trace; give only --trace")
        return json_path, output_path
    if output_path is not None and json_path is not None and output_path != json_path:
        raise click.UsageError(f"-o {output_path} and --json {json_path} both name the results JSON; give one")
    return output_path or json_path, trace_path


def _fmt(v, spec: str = ".3g") -> str:
    import math

    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _echo_summary(result) -> None:
    """The command's summary on stdout: the runs' verdicts or the sweep's limits, the delay sweep,
    and the price table."""
    if result.sweep is not None:
        _echo_sweep(result)
    else:
        _echo_runs(result)
    if result.delay_sweep is not None:
        _echo_delays(result)
    if result.contact is not None:
        _echo_price(result)


def _echo_runs(result) -> None:
    names, gains = result.names, result.gains
    if result.request.gains is None:
        click.echo("gains: " + ", ".join(f"{nm} {g:g}" for nm, g in gains.items())
                   + " (the standard at its predicted limit rounded down, the others at three times that)")
    v = result.verdict
    if v is None:
        sc = result.request.scenario
        click.echo(f"--duration {sc.duration_s} s ends before the criterion's window (hold from "
                   f"{sc.hold_start_s:.2f} s + {result.criterion_span_s:.3g} s): no stability verdict")
        return
    for i, nm in enumerate(names):
        p = result.predicted.get(nm)
        limit = f"predicted limit {p.lambda_max:.3g}" if p is not None else "no linear prediction"
        click.echo(f"{nm:<23} lambda={gains[nm]:g}: {'stable' if v.stable[i] else 'UNSTABLE'} (max gap "
                   f"{v.max_gap_m[i] * 1e6:.1f} um, oscillation {v.oscillation_rms_m[i] * 1e6:.2f} um rms; {limit})")


def _echo_sweep(result) -> None:
    import math

    res = result.sweep
    click.echo(f"{'compensator':<23}{'simulated':>11}{'predicted':>11}{'sim/pred':>10}{'x standard':>12}"
               f"  {'first unstable run'}")
    std = res.lambda_max.get("standard")
    for nm in result.names:
        s = res.lambda_max[nm]
        p = result.predicted[nm].lambda_max if nm in result.predicted else None
        mark = "+" if res.censored[nm] else ""
        ratio = s / std if std is not None and math.isfinite(std) and math.isfinite(s) else None
        fl = res.failure.get(nm)
        how = f"  {fl.lam:g}: {fl.mode} at {fl.frequency_hz:.0f} Hz" if fl is not None else ""
        click.echo(f"{nm:<23}{_fmt(s):>10}{mark:1}{_fmt(p):>11}{_fmt(s / p if p else None, '.2f'):>10}"
                   f"{_fmt(ratio, '.1f'):>12}{how}")
    if any(res.censored.values()):
        click.echo("+ stable over the whole sweep: the limit lies above HI")


def _echo_delays(result) -> None:
    ds = result.delay_sweep
    click.echo("largest stable gain against the communication delay each way (simulated, predicted in brackets):")
    click.echo(f"{'compensator':<23}" + "".join(f"{f'{d:g} ms':>16}" for d in ds.delay_ms))
    for nm in result.names:
        pred = ds.predicted.get(nm)
        cells = [f"{_fmt(s)}{'+' if c else ''}" + (f" ({_fmt(pred[i])})" if pred is not None else "")
                 for i, (s, c) in enumerate(zip(ds.lambda_max[nm], ds.censored[nm]))]
        click.echo(f"{nm:<23}" + "".join(f"{c:>16}" for c in cells))


def _echo_price(result) -> None:
    lam = result.request.transparency_lambda
    click.echo("the price at contact: the hand's force error (rms, relative to lambda Fc) during the press, "
               "the settling of the contact force, the passivity controller's dissipation:")
    click.echo(f"{'compensator':<23}{'lambda':>8}{'force error':>13}{'settling s':>12}{'dissipated J':>14}"
               f"{'stable':>8}")
    tables = [(f"at the common lambda {lam:g}", result.contact)]
    if result.contact_at_limit is not None:
        tables.append(("at each one's largest stable gain", result.contact_at_limit))
    for title, table in tables:
        click.echo(f"  {title}:")
        for nm, f in table.items():
            click.echo(f"{nm:<23}{f.lam:>8g}{_fmt(f.force_error_rms, '.1%'):>13}{_fmt(f.settling_s, '.3f'):>12}"
                       f"{_fmt(f.dissipated_j, '.3g'):>14}{'yes' if f.stable else 'no':>8}")
