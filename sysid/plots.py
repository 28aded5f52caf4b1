"""All plotting lives here (the one module that imports matplotlib).

Functions take result objects or arrays, never compute identification results themselves, and return
the figure; the CLI saves it. Axes carry units; Bode plots use log frequency.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sysid.errors import ParameterError

PLOT_FORMATS = ("png", "pdf", "svg")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ------------------------------------------------------------------------------------- saving


def check_plot_path(path) -> str:
    """The matplotlib format a plot file's extension names (``"png"``, ``"pdf"`` or ``"svg"``).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; its extension is matched case-insensitively.

    Returns
    -------
    str
        The format, lower case.

    Raises
    ------
    ParameterError
        If the extension is none of :data:`PLOT_FORMATS`; the message names it and the allowed ones.
    """
    suffix = Path(path).suffix
    fmt = suffix[1:].lower()
    if fmt not in PLOT_FORMATS:
        what = f"extension {suffix!r}" if suffix else "no extension"
        allowed = ", ".join(f".{f}" for f in PLOT_FORMATS)
        raise ParameterError(f"{path}: {what} is not a plot format; name the file {allowed}")
    return fmt


def save(fig, path) -> None:
    """Write ``fig`` to ``path`` atomically, in the format its extension names.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or os.PathLike
        ``.png``, ``.pdf`` or ``.svg`` (any case). An existing file is replaced: the commands refuse
        existing outputs (``--force``) before any work is done.

    Raises
    ------
    ParameterError
        For any other extension, before anything is written (:func:`check_plot_path`).

    Notes
    -----
    The file appears complete or not at all (:func:`sysid.io.atomic.atomic_file`). PDF and SVG
    carry no creation date and SVG ids are salted with a constant, so the same figure gives the
    same bytes.
    """
    import matplotlib

    from sysid.io.atomic import atomic_file

    fmt = check_plot_path(path)
    metadata = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}.get(fmt)
    with matplotlib.rc_context({"svg.hashsalt": "teleid"}), atomic_file(path, force=True) as fh:
        fig.savefig(fh, format=fmt, dpi=120, metadata=metadata)
    _plt().close(fig)


# ------------------------------------------------------------------------------------- figures


def excitation_plot(exc):
    """The excitation force against time."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(exc.time_s, exc.force_n, lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [N]")
    ax.set_title("Excitation")
    fig.tight_layout()
    return fig


def record_plot(time_s, force_n, position_m):
    """The paper's Fig. 9: swept-sine force input and the motor position response against time."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    a1.plot(time_s, force_n, lw=0.5)
    a1.set_ylabel("force Ff [N]")
    a1.set_title("Swept sine input and master response (paper Fig. 9)")
    a2.plot(time_s, np.asarray(position_m) * 1e3, lw=0.7, color="C1")
    a2.set_ylabel("motor position xm [mm]")
    a2.set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def cancellation_plot(result, *, ax=None):
    """The paper's Fig. 11: magnitude of the raw and the cancelled master response, data and model.

    ``result`` is a :class:`sysid.cancellation.verify.VerifyResult`; the lower panel shows the attenuation
    factor |Gf| / |Gf - Ghat| (data and model) with the band of interest shaded.
    """
    plt = _plt()
    if ax is None:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True,
                                     gridspec_kw={"height_ratios": [3, 2]})
    else:
        a1, a2 = ax
        fig = a1.figure
    r = result
    a1.loglog(r.f_hz, np.abs(r.etfe_raw), ".", ms=2, color="C0", alpha=0.6, label="data: raw position")
    a1.loglog(r.f_hz, np.abs(r.etfe_cancelled), ".", ms=2, color="C3", alpha=0.6,
              label="data: with cancellation")
    a1.loglog(r.model_f_hz, np.abs(r.model_raw_grid), "-", color="C0", lw=1.2, label="full model")
    a1.loglog(r.model_f_hz, np.abs(r.model_cancelled_grid), "-", color="C3", lw=1.2,
              label="full model with cancellation")
    a1.set_ylabel("|xm / Ff| [m/N]")
    a1.set_title("Induced master motion with and without cancellation (paper Fig. 11)")
    a1.legend(fontsize=8, loc="lower left")
    a2.loglog(r.f_hz, r.attenuation_data, ".", ms=2, color="C2", alpha=0.6, label="data")
    a2.loglog(r.model_f_hz, np.abs(r.model_raw_grid) / np.abs(r.model_cancelled_grid), "-",
              color="k", lw=1.0, label="model")
    a2.axhline(1.0, color="0.5", lw=0.8, ls=":")
    a2.set_ylabel("attenuation |Gf| / |Gf - Ĝf|")
    a2.set_xlabel("frequency [Hz]")
    a2.legend(fontsize=8, loc="upper left")
    for a in (a1, a2):
        a.axvspan(*r.band_hz, color="0.9", zorder=0)
        if r.structural_hz:
            a.axvline(r.structural_hz, color="0.6", lw=0.8, ls="--")
        a.grid(True, which="both", lw=0.3, alpha=0.5)
    fig.tight_layout()
    return fig


def fit_plot(fr, curves, *, title="Master frequency response and fitted models (paper Fig. 10)"):
    """The paper's Fig. 10: ETFE magnitude and phase against log frequency with the fitted models.

    ``fr`` is a :class:`sysid.frequency_response.FrequencyResponse`; ``curves`` is a sequence of
    ``(label, response)`` pairs, each a complex response [m/N] already evaluated on ``fr.f_hz``.
    """
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.loglog(fr.f_hz, np.abs(fr.raw_response), ".", ms=2, color="0.6", label="ETFE (unsmoothed)")
    a1.loglog(fr.f_hz, fr.magnitude, "-", lw=1.2, color="k", label=f"ETFE ({fr.smooth_bins}-bin boxcar)")
    a2.semilogx(fr.f_hz, np.degrees(fr.phase), "-", lw=1.2, color="k")
    for i, (label, response) in enumerate(curves):
        response = np.asarray(response)
        a1.loglog(fr.f_hz, np.abs(response), "--", lw=1.2, color=f"C{i}", label=label)
        # Put the model's unwrapped phase on the ETFE's branch at the lowest frequency.
        ph = np.unwrap(np.angle(response))
        ph += 2 * np.pi * np.round((fr.phase[0] - ph[0]) / (2 * np.pi))
        a2.semilogx(fr.f_hz, np.degrees(ph), "--", lw=1.2, color=f"C{i}")
    a1.set_ylabel("magnitude |Xm/Ff| [m/N]")
    a1.set_title(title)
    a1.legend(fontsize=8)
    a1.grid(True, which="both", alpha=0.3)
    a2.set_ylabel("phase [deg]")
    a2.set_xlabel("frequency [Hz]")
    a2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def contact_plot(trace, names, *, window_s: float | None = None):
    """The paper's Fig. 12: slave position at hard contact, one trace per compensator.

    ``trace`` is a :class:`sysid.trace.Trace` with ``slave_position_m`` (and, if recorded,
    ``contact_force_n``); the plot starts shortly before the first touch of any run.
    """
    plt = _plt()
    t = trace.time_s
    xs = trace["slave_position_m"]
    wall = trace.wall_m
    touched = [np.nonzero(xs[i] > wall)[0] for i in range(xs.shape[0])]
    first = min((tt[0] for tt in touched if tt.size), default=0)
    t0 = max(t[first] - 0.05, 0.0)
    t1 = t[-1] if window_s is None else t0 + window_s
    sel = (t >= t0) & (t <= t1)
    fig, (ax, az) = plt.subplots(2, 1, figsize=(8, 6))
    for i, nm in enumerate(names):
        ax.plot(t[sel], (xs[i, sel] - wall) * 1e3, lw=0.9, label=f"{nm} (lambda = {trace.lam[i]:g})")
    ax.axhline(0.0, color="k", lw=0.6, ls="--")
    ax.text(t[sel][0], 0.0, " wall", va="bottom", fontsize=8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("slave position - wall [mm]")
    ax.set_title("Slave at hard contact, with and without cancellation (paper Fig. 12)")
    ax.legend(loc="best", fontsize=8)
    # The hold, at micrometre scale: where the contact loop's oscillation shows.
    hold = t >= trace.hold_start_s
    for i, nm in enumerate(names):
        az.plot(t[hold], (xs[i, hold] - wall) * 1e6, lw=0.7, label=nm)
    az.set_xlabel("time [s]")
    az.set_ylabel("slave position - wall [um]")
    az.set_title("Press and hold (zoom)", fontsize=9)
    fig.tight_layout()
    return fig

