"""``teleid record --testbed 3-axis``: play an N-axis excitation on a simulated N-axis master and log every axis.

The excitation is ``teleid excite --axes N``'s (force (samples, N)); the log is an N-axis teleid log
(:func:`sysid.io.logs.write_axis_log`: force and position (samples, N) per trial) of the motor
encoders, on :func:`sysid.simulated_rig.simulate_axes_master`.
"""

from __future__ import annotations

import click

from cli.common import command_line, working


def record_axes(excitation, out, testbed, trials: int, seed: int, ideal: bool, plot_path, force: bool) -> None:
    """The record command's work for an N-axis testbed (its options as the one-axis command's)."""
    import json

    import numpy as np

    from cli.record import saturation_warning
    from sysid.errors import InputError
    from sysid.io.atomic import check_outputs
    from sysid.io.axis_log import LogAxes
    from sysid.io.coupled_testbed_file import load_coupled_testbed
    from sysid.io.excitation_file import read_excitation
    from sysid.io.logs import write_axis_log
    from sysid.io.provenance import provenance
    from sysid.simulated_rig import simulate_axes_master

    if plot_path is not None:
        raise click.UsageError("--plot draws one axis's record (Fig. 9); an N-axis log has none to draw")
    tb = load_coupled_testbed(testbed)
    if ideal:
        tb = tb.ideal()
    n = tb.n_axes
    exc = read_excitation(excitation)
    if exc.force_n.ndim != 2 or exc.force_n.shape[1] != n:
        have = 1 if exc.force_n.ndim == 1 else exc.force_n.shape[1]
        raise InputError(f"{excitation}: an excitation for {have} axis(es); testbed {tb.name!r} has {n}: make one "
                         f"with teleid excite --axes {n}")
    check_outputs([out], force=force)
    warning = saturation_warning(float(np.max(np.abs(exc.force_n))), tb.master.force_limit, "master.force_limit")
    if warning:
        click.echo(warning, err=True)
    rng = np.random.default_rng(seed)
    forces = np.tile(exc.force_n, (trials, 1, 1))
    seconds = exc.force_n.shape[0] / exc.sample_rate_hz
    with working(f"simulating {trials} trial(s) of {seconds:g} s on {n} axes"):
        positions = simulate_axes_master(tb, forces, exc.sample_rate_hz, rng=rng)
    names = [f"trial-{i + 1:03d}" for i in range(trials)]
    attrs = provenance(command_line(), testbed=str(testbed), seed=seed)
    attrs["testbed_json"] = json.dumps(tb.to_dict())
    attrs["excitation"] = str(excitation)
    write_axis_log(out, {nm: (forces[i], positions[i]) for i, nm in enumerate(names)}, LogAxes.of(n),
                   sample_rate_hz=exc.sample_rate_hz, attrs=attrs, force=force)
    modes = ", ".join(f"{m.frequency_hz:.1f} Hz" for m in tb.master_model().modes())
    click.echo(f"wrote {out}: {trials} trials x {exc.force_n.shape[0]} samples x {n} axes at {exc.sample_rate_hz:g} Hz "
               f"on testbed {tb.name!r} (modes {modes}; coupling {tb.coupling_db():.1f} dB), seed {seed}")
