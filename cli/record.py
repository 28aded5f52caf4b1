"""``teleid record``: play an excitation on the bundled simulated master and log the response.

A testbed with a ``drive`` or ``sensor`` section is played on its measurement chain
(:func:`sysid.simulated_rig.simulate_rig`) and logged as its sensor measures (position, velocity or
acceleration); without them, on :func:`sysid.simulated_rig.simulate_master`. An excitation whose
peak exceeds the testbed's force limit is warned about before it is played: the drive clips it,
and the log keeps the commanded force, as a real rig's does.
"""

from __future__ import annotations

from pathlib import Path

import click

from .common import TestbedSource, command_line, force_option, plot_option, working


@click.command()
@click.option("-e", "--excitation", type=click.Path(exists=True, dir_okay=False, path_type=Path), required=True,
              metavar="SWEEP.h5", help="Excitation file from `teleid excite`.")
@click.option("-o", "--output", "out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              metavar="LOG.h5", help="Log file to write (.h5).")
@click.option("--testbed", type=TestbedSource(), default=None, metavar="TESTBED.json|NAME",
              help="Testbed file or a bundled testbed's name: default, backlash, realistic, 3-axis, 3-axis-strong "
                   "(default: default); its drive and sensor sections, if any, set the measurement chain. An "
                   "N-axis testbed plays an N-axis excitation.")
@click.option("--trials", type=click.IntRange(1, 1000), default=3, show_default=True,
              help="Trials to record: the excitation played that many times, each with its own noise.")
@click.option("--seed", type=click.IntRange(0), default=1, show_default=True, help="Seed of the noise and drift.")
@click.option("--ideal", is_flag=True,
              help="Switch off every non-ideality (noise, quantisation, friction, backlash, drift).")
@plot_option("The paper's Fig. 9 (png, pdf or svg, from the extension).")
@force_option
def record(excitation, out, testbed, trials, seed, ideal, plot_path, force):
    """Play EXCITATION on the simulated master held by a hand and write a teleid log.

    An N-axis testbed (3-axis, 3-axis-strong, or a file with n_axes) plays an N-axis excitation
    (teleid excite --axes N) and writes an N-axis log.
    """
    import json

    import numpy as np

    from sysid.io.coupled_testbed_file import is_coupled_source

    if is_coupled_source(testbed):
        from cli.record_axes import record_axes

        record_axes(excitation, out, testbed, trials, seed, ideal, plot_path, force)
        return

    from sysid.io.atomic import check_outputs
    from sysid.io.excitation_file import read_excitation
    from sysid.io.logs import write_log
    from sysid.io.provenance import provenance
    from sysid.io.testbed_file import load_testbed
    from sysid.simulated_rig import rig_from_testbed, simulate_master, simulate_rig

    tb = load_testbed(testbed)
    if ideal:
        tb = tb.ideal()
    exc = read_excitation(excitation)
    if exc.force_n.ndim != 1:
        from sysid.errors import InputError

        raise InputError(f"{excitation}: an excitation for {exc.force_n.shape[1]} axes; testbed {tb.name!r} has one "
                         "(an N-axis testbed: --testbed 3-axis)")
    rig = rig_from_testbed(tb) if tb.has_chain else None
    if plot_path is not None and rig is not None and rig.output_kind != "position":
        raise click.UsageError(f"--plot draws the motor position (Fig. 9); testbed {tb.name!r} logs {rig.output_kind}")
    check_outputs([out, plot_path], force=force)
    warning = saturation_warning(float(np.max(np.abs(exc.force_n))), *tb.command_limit())
    if warning:
        click.echo(warning, err=True)
    rng = np.random.default_rng(seed)
    forces = np.tile(exc.force_n, (trials, 1))
    with working(f"simulating {trials} trial(s) of {exc.force_n.size / exc.sample_rate_hz:g} s"):
        if rig is None:
            positions = simulate_master(tb, forces, exc.sample_rate_hz, rng=rng)
            output_kind = "position"
        else:
            positions = simulate_rig(rig, forces, exc.sample_rate_hz, rng=rng)
            output_kind = rig.output_kind
    names = [f"trial-{i + 1:03d}" for i in range(trials)]
    attrs = provenance(command_line(), testbed=str(testbed) if testbed else "bundled default", seed=seed)
    attrs["testbed_json"] = json.dumps(tb.to_dict())
    attrs["excitation"] = str(excitation)
    write_log(
        out,
        {n: (forces[i], positions[i]) for i, n in enumerate(names)},
        sample_rate_hz=exc.sample_rate_hz,
        output_kind=output_kind,
        attrs=attrs,
        force=force,
    )
    if plot_path is not None:
        from sysid import plots

        plots.save(plots.record_plot(exc.time_s, forces[0], positions[0]), plot_path)
    model = tb.master_model()
    modes = ", ".join(f"{m.frequency_hz:.1f} Hz" for m in model.modes())
    click.echo(f"wrote {out}: {trials} trials x {exc.force_n.size} samples at {exc.sample_rate_hz:g} Hz "
               f"on testbed {tb.name!r} (modes {modes}), seed {seed}")
    if rig is not None:
        click.echo(f"  measured through {chain_summary(rig)}")
    if plot_path is not None:
        click.echo(f"wrote {plot_path}")


def saturation_warning(peak_n: float, limit_n: float, where: str) -> str | None:
    """The one-line warning for an excitation the drive will clip, or None."""
    if peak_n <= limit_n:
        return None
    return (f"warning: the excitation's peak {peak_n:g} N exceeds {where} = {limit_n:g} N; the drive will clip "
            "it and the log records the commanded force, not the clipped one, so the saturation shows only in the "
            "response")


def chain_summary(rig) -> str:
    """One line naming the chain's parts, e.g. 'a 400 Hz drive pole, 1.2 ms latency, a velocity sensor'."""
    parts = []
    if rig.drive_pole_hz:
        parts.append(f"a {rig.drive_pole_hz:g} Hz drive pole")
    if rig.latency_s:
        parts.append(f"{rig.latency_s * 1e3:g} ms latency")
    sensor = f"{'an' if rig.output_kind == 'acceleration' else 'a'} {rig.output_kind} sensor"
    if rig.highpass_hz:
        sensor += f" AC-coupled at {rig.highpass_hz:g} Hz (order {rig.highpass_order})"
    if rig.lowpass_hz:
        sensor += f", low-pass {rig.lowpass_hz:g} Hz (order {rig.lowpass_order})"
    return ", ".join(parts + [sensor])
