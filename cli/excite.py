"""``teleid excite``: design the identification excitation (the paper's swept sine by default)."""

from __future__ import annotations

from pathlib import Path

import click

from .common import command_line, force_option


@click.command()
@click.option("--f-start", type=float, default=200.0, show_default=True, help="Start frequency [Hz].")
@click.option("--f-stop", type=float, default=0.1, show_default=True, help="Stop frequency [Hz].")
@click.option("--duration", type=float, default=3.0, show_default=True, help="Sweep duration [s].")
@click.option("--rate", type=float, default=5000.0, show_default=True, help="Sample (servo) rate [Hz].")
@click.option("--amplitude", type=float, default=1.0, show_default=True, help="Force amplitude [N].")
@click.option("--shape", type=click.Choice(["log", "linear"]), default="log", show_default=True)
@click.option("--fade", type=float, default=0.01, show_default=True, help="Cosine taper at both ends [s].")
@click.option("--tail", type=float, default=0.0, show_default=True, help="Zero force appended to let the response settle [s].")
@click.option("-o", "--output", "out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Excitation file (.h5).")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False, path_type=Path), help="Also write a time,force table.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=Path), help="Plot the force against time (PNG).")
@force_option
def excite(f_start, f_stop, duration, rate, amplitude, shape, fade, tail, out, csv_path, plot_path, force):
    """Design a swept-sine excitation and write it as HDF5 (and optionally CSV)."""
    from sysid.identification.excitation import SweepDesign, swept_sine
    from sysid.io.atomic import check_outputs
    from sysid.io.excitation_file import write_excitation
    from sysid.io.provenance import provenance

    design = SweepDesign(
        f_start_hz=f_start, f_stop_hz=f_stop, duration_s=duration, sample_rate_hz=rate,
        amplitude_n=amplitude, shape=shape, fade_s=fade, tail_s=tail,
    ).validate()
    check_outputs([out, csv_path, plot_path], force=force)
    exc = swept_sine(design)
    write_excitation(out, exc, attrs=provenance(command_line()), force=force)
    if csv_path is not None:
        _write_force_csv(csv_path, exc, force=force)
    if plot_path is not None:
        from sysid import plots

        plots.save(plots.excitation_plot(exc), plot_path)
    click.echo(
        f"wrote {out}: {shape} sweep {f_start:g} -> {f_stop:g} Hz over {duration:g} s"
        f" (+{tail:g} s tail) at {rate:g} Hz, {exc.force_n.size} samples, amplitude {amplitude:g} N"
    )
    for p in (csv_path, plot_path):
        if p is not None:
            click.echo(f"wrote {p}")


def _write_force_csv(path, exc, *, force):
    from sysid.io.atomic import write_text_atomic

    t = exc.time_s
    lines = ["time,force"] + [f"{ti!r},{fi!r}" for ti, fi in zip(t.tolist(), exc.force_n.tolist(), strict=True)]
    write_text_atomic(path, "\n".join(lines) + "\n", force=force)
