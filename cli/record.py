"""``teleid record``: play an excitation on the bundled simulated master and log the response."""

from __future__ import annotations

from pathlib import Path

import click

from .common import command_line, force_option


@click.command()
@click.option("-e", "--excitation", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Excitation file from `teleid excite`.")
@click.option("-o", "--output", "out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Log file to write (.h5).")
@click.option("--testbed", type=click.Path(dir_okay=False, path_type=Path), help="Testbed JSON (default: the bundled one).")
@click.option("--trials", type=click.IntRange(1, 1000), default=3, show_default=True)
@click.option("--seed", type=click.IntRange(0), default=1, show_default=True, help="Seed of the noise and drift.")
@click.option("--ideal", is_flag=True, help="Switch off every non-ideality (noise, quantisation, friction, backlash, drift).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=Path), help="The paper's Fig. 9 (PNG).")
@force_option
def record(excitation, out, testbed, trials, seed, ideal, plot_path, force):
    """Play EXCITATION on the simulated master held by a hand and write a teleid log."""
    import json

    import numpy as np

    from sysid.io.atomic import check_outputs
    from sysid.io.excitation_file import read_excitation
    from sysid.io.logs import write_log
    from sysid.io.provenance import provenance
    from sysid.io.testbed_file import load_testbed
    from sysid.simulated_rig import simulate_master

    tb = load_testbed(testbed)
    if ideal:
        tb = tb.ideal()
    exc = read_excitation(excitation)
    check_outputs([out, plot_path], force=force)
    rng = np.random.default_rng(seed)
    forces = np.tile(exc.force_n, (trials, 1))
    positions = simulate_master(tb, forces, exc.sample_rate_hz, rng=rng)
    names = [f"trial-{i + 1:03d}" for i in range(trials)]
    attrs = provenance(command_line(), testbed=str(testbed) if testbed else "bundled default", seed=seed)
    attrs["testbed_json"] = json.dumps(tb.to_dict())
    attrs["excitation"] = str(excitation)
    write_log(
        out,
        {n: (forces[i], positions[i]) for i, n in enumerate(names)},
        sample_rate_hz=exc.sample_rate_hz,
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
    if plot_path is not None:
        click.echo(f"wrote {plot_path}")
