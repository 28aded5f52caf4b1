"""``teleid excite``: design the identification excitation (the paper's swept sine by default).

``--shape log|linear`` is the swept sine, ``binary`` a random binary signal, ``multisine`` whole
periods of a multisine; for the last two ``--f-start`` and ``--f-stop`` are the band's edges, in
either order. ``--force-limit`` warns, before the file is written, when the design's peak force
exceeds what the drive it is meant for passes. ``--axes N`` plays the design on N axes: a sweep or a
binary signal on one axis at a time (each segment followed by ``--tail``, 1 s by default, to come
to rest), a multisine on every axis at once with Hadamard signs
(:func:`sysid.multiaxis.excitation.for_axes`).
"""

from __future__ import annotations

from pathlib import Path

import click

from .common import command_line, force_option, plot_option, working

SWEEP_SHAPES = ("log", "linear")

# The options that shape only some designs, and the shapes they belong to; giving one to another
# shape is refused rather than ignored.
SHAPE_OPTIONS = {
    "fade": SWEEP_SHAPES,
    "tail": SWEEP_SHAPES + ("binary",),
    "hold": ("binary",),
    "seed": ("binary", "multisine"),
    "periods": ("multisine",),
    "phases": ("multisine",),
}


@click.command()
@click.option("--f-start", type=float, default=200.0, show_default=True,
              help="Start frequency [Hz]; for binary and multisine, one edge of the band.")
@click.option("--f-stop", type=float, default=0.1, show_default=True,
              help="Stop frequency [Hz]; for binary and multisine, the other edge of the band.")
@click.option("--duration", type=float, default=3.0, show_default=True,
              help="Duration [s] of the sweep, the binary signal, or all periods of the multisine.")
@click.option("--rate", type=float, default=5000.0, show_default=True, help="Sample (servo) rate [Hz].")
@click.option("--amplitude", type=float, default=1.0, show_default=True, help="Force amplitude (peak) [N].")
@click.option("--shape", type=click.Choice(["log", "linear", "binary", "multisine"]), default="log",
              show_default=True,
              help="log or linear: a swept sine from --f-start to --f-stop (the paper's: log); binary: a random "
                   "+-amplitude signal; multisine: whole periods of every harmonic in the band.")
@click.option("--fade", type=float, default=None, metavar="S",
              help="Cosine taper at both ends of a sweep [s]  [default: 0.01]")
@click.option("--tail", type=float, default=None, metavar="S",
              help="Zero force appended to let the response settle [s]  [default: 0]")
@click.option("--hold", type=int, default=None, metavar="N",
              help="Binary: samples between sign decisions  [default: floor(rate / (8 f_hi))]")
@click.option("--periods", type=int, default=None, metavar="N",
              help="Multisine: whole periods in --duration  [default: 4]")
@click.option("--phases", type=click.Choice(["random", "schroeder"]), default=None,
              help="Multisine phases: random, or Schroeder's low-crest-factor design (1970)  [default: random]")
@click.option("--seed", type=click.IntRange(0), default=None, metavar="N",
              help="Binary and random multisine: seed  [default: 1]")
@click.option("--force-limit", type=click.FloatRange(min=0, min_open=True), default=None, metavar="F",
              help="Warn when the peak force exceeds this drive limit [N].")
@click.option("--axes", "n_axes", type=click.IntRange(1, 16), default=1, show_default=True,
              help="Axes of the master: a sweep or binary signal is played on one axis at a time (each followed "
                   "by --tail, default 1 s for N > 1), a multisine on all at once with Hadamard signs.")
@click.option("-o", "--output", "out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              metavar="SWEEP.h5", help="Excitation file (.h5).")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False, path_type=Path), metavar="SWEEP.csv",
              help="Also write a time,force table.")
@plot_option("Plot the force against time (png, pdf or svg, from the extension).")
@force_option
def excite(f_start, f_stop, duration, rate, amplitude, shape, fade, tail, hold, periods, phases, seed, force_limit,
           n_axes, out, csv_path, plot_path, force):
    """Design an excitation and write it as HDF5 (and optionally CSV)."""
    from sysid.identification.excitation import peak_force_n
    from sysid.io.atomic import check_outputs
    from sysid.io.excitation_file import write_excitation
    from sysid.io.provenance import provenance
    from sysid.multiaxis.excitation import AXIS_SETTLE_S, for_axes

    given = {"fade": fade, "tail": tail, "hold": hold, "seed": seed, "periods": periods, "phases": phases}
    for name, value in given.items():
        if value is not None and shape not in SHAPE_OPTIONS[name]:
            raise click.UsageError(f"--{name} applies to --shape {' or '.join(SHAPE_OPTIONS[name])}, not {shape}")
    if n_axes > 1 and tail is None and shape in SHAPE_OPTIONS["tail"]:
        given["tail"] = AXIS_SETTLE_S  # each axis's segment comes to rest before the next starts
    design, make = _design(shape, f_start, f_stop, duration, rate, amplitude, given)
    check_outputs([out, csv_path, plot_path], force=force)
    exc = make(design)
    one_axis = exc
    if n_axes > 1:
        exc = for_axes(exc, n_axes)
    peak = peak_force_n(exc)
    if force_limit is not None and peak > force_limit:
        click.echo(f"warning: the excitation's peak {peak:g} N exceeds --force-limit {force_limit:g} N; "
                   "a drive with that limit will clip it", err=True)
    write_excitation(out, exc, attrs=provenance(command_line()), force=force)
    if csv_path is not None:
        with working(f"writing {csv_path}"):
            _write_force_csv(csv_path, exc, force=force)
    if plot_path is not None:
        from sysid import plots

        plots.save(plots.excitation_plot(exc), plot_path)
    click.echo(f"wrote {out}: {_summary(one_axis)}{_axes_summary(exc)}")
    for p in (csv_path, plot_path):
        if p is not None:
            click.echo(f"wrote {p}")


def _design(shape, f_start, f_stop, duration, rate, amplitude, given):
    """The validated design of ``shape`` and the function that generates it."""
    from sysid.identification.excitation import (
        BinaryDesign,
        MultisineDesign,
        SweepDesign,
        multisine,
        random_binary,
        swept_sine,
    )

    common = {"duration_s": duration, "sample_rate_hz": rate, "amplitude_n": amplitude}
    band = {"f_lo_hz": min(f_start, f_stop), "f_hi_hz": max(f_start, f_stop)}
    seed = 1 if given["seed"] is None else given["seed"]
    tail = 0.0 if given["tail"] is None else given["tail"]
    if shape == "binary":
        return BinaryDesign(**band, **common, hold_samples=given["hold"], seed=seed, tail_s=tail).validate(), \
            random_binary
    if shape == "multisine":
        design = MultisineDesign(**band, **common, periods=4 if given["periods"] is None else given["periods"],
                                 phases=given["phases"] or "random", seed=seed)
        return design.validate(), multisine
    fade = 0.01 if given["fade"] is None else given["fade"]
    design = SweepDesign(f_start_hz=f_start, f_stop_hz=f_stop, shape=shape, fade_s=fade, tail_s=tail, **common)
    return design.validate(), swept_sine


def _summary(exc) -> str:
    d, n, fs = exc.design, exc.force_n.size, exc.sample_rate_hz
    if d.shape == "binary":
        return (f"random binary +-{d.amplitude_n:g} N, a new sign every {d.hold_samples} samples (flat to "
                f"{fs / (8 * d.hold_samples):.4g} Hz, band {d.f_lo_hz:g}-{d.f_hi_hz:g} Hz), seed {d.seed}, "
                f"{d.duration_s:g} s (+{d.tail_s:g} s tail) at {fs:g} Hz, {n} samples")
    if d.shape == "multisine":
        a = exc.attrs
        phases = f"random-phase (seed {d.seed})" if d.phases == "random" else "Schroeder-phase"
        return (f"{phases} multisine on {a['last_bin'] - a['first_bin'] + 1} bins "
                f"{a['first_bin'] * a['bin_spacing_hz']:g}-{a['last_bin'] * a['bin_spacing_hz']:g} Hz "
                f"(every {a['bin_spacing_hz']:g} Hz), {d.periods} periods of {d.duration_s / d.periods:g} s "
                f"at {fs:g} Hz, {n} samples, peak {d.amplitude_n:g} N")
    return (f"{d.shape} sweep {d.f_start_hz:g} -> {d.f_stop_hz:g} Hz over {d.duration_s:g} s"
            f" (+{d.tail_s:g} s tail) at {fs:g} Hz, {n} samples, amplitude {d.amplitude_n:g} N")


def _axes_summary(exc) -> str:
    if exc.n_axes == 1:
        return ""
    a = exc.attrs
    if a["axis_layout"] == "hadamard":
        return (f"; on {exc.n_axes} axes at once with the signs of a {a['hadamard_order']}x{a['hadamard_order']} "
                f"Hadamard matrix, {a['hadamard_order']} segments of {a['segment_samples']} samples, "
                f"{exc.force_n.shape[0]} in all")
    return (f"; on {exc.n_axes} axes one at a time, {exc.n_axes} segments of {a['segment_samples']} samples, "
            f"{exc.force_n.shape[0]} in all")


def _write_force_csv(path, exc, *, force):
    from sysid.io.atomic import write_text_atomic

    t = exc.time_s
    if exc.n_axes > 1:
        from sysid.io.axis_log import default_axis_names

        header = ",".join(["time", *(f"force_{a}" for a in default_axis_names(exc.n_axes))])
        rows = [",".join(repr(v) for v in (ti, *fi)) for ti, fi in zip(t.tolist(), exc.force_n.tolist(), strict=True)]
        write_text_atomic(path, "\n".join([header, *rows]) + "\n", force=force)
        return
    lines = ["time,force"] + [f"{ti!r},{fi!r}" for ti, fi in zip(t.tolist(), exc.force_n.tolist(), strict=True)]
    write_text_atomic(path, "\n".join(lines) + "\n", force=force)
