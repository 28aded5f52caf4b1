"""All plotting lives here (the one module that imports matplotlib, and only inside its functions).

Functions take result objects or arrays the library already produced, never compute identification
results themselves, and return a :class:`matplotlib.figure.Figure`; the CLI saves it with
:func:`save`, whose format follows the file's extension (png, pdf or svg). The figures are not
registered with pyplot (no GUI, no global state; PNG is rendered by Agg). Axes carry units (the
log's, as the caller passes them), Bode plots use log frequency, and log axes carry plain tick
labels (6, 20, 100, 0.5) at every decade and, where the axis has room, at 2 and 5 between them.
Legends stand beside their axes, where they cover no data, bar or label; the figures of the gain
sweep put every figure and failure under their bars for the same reason. Titles and legend swatches
say what is drawn: Fig. 12 compares with and without cancellation only when both are drawn, and
no translucent shade is drawn over another (the fit bands: the narrowest shaded, the others marked
at their edges).

The paper's figures (Kuchenbecker & Niemeyer, IMECE 2004):

* Fig. 9, :func:`record_plot`: the swept-sine force and the master's response against time.
* Fig. 10, :func:`fit_plot`: ETFE magnitude, phase and coherence with the fitted models.
* Fig. 11, :func:`cancellation_plot`: induced master motion with and without cancellation.
* Fig. 12, :func:`contact_plot`: the slave at hard contact, with and without cancellation.

and more: :func:`sweep_plot` (largest stable gain per compensator and the transparency it costs),
:func:`delay_plot` (the stable gain against the communication delay) and :func:`loop_gain_plot`
(the contact loop's gain, Eq. 1 and Eq. 6, with its margins).
"""

from __future__ import annotations

import functools
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sysid.checks import check_output_kind
from sysid.errors import ParameterError

__all__ = [
    "BAND_COLORS",
    "COHERENCE_THRESHOLD",
    "NYQUIST_WINDOW",
    "PLOT_FORMATS",
    "ModelCurve",
    "cancellation_plot",
    "check_plot_path",
    "contact_plot",
    "delay_plot",
    "display_phase_deg",
    "etfe_label",
    "excitation_plot",
    "fit_plot",
    "loop_gain_plot",
    "record_plot",
    "save",
    "sweep_plot",
]

PLOT_FORMATS = ("png", "pdf", "svg")

COHERENCE_THRESHOLD = 0.5  # bins at or above it are "coherent": their phase is unwrapped (fit_plot)

BAND_COLORS = ("tab:cyan", "tab:olive", "tab:purple")  # fit bands, apart from the models' C0, C1, ...

NYQUIST_WINDOW = 2.0  # half-width of the Nyquist plot's window around the origin, at least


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
    The file appears complete or not at all (:func:`sysid.io.atomic.write_with`). PDF and SVG
    carry no creation date and SVG ids are salted with a constant, so the same figure gives the
    same bytes.
    """
    import matplotlib

    from sysid.io.atomic import write_with

    fmt = check_plot_path(path)
    metadata = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}.get(fmt)
    with matplotlib.rc_context({"svg.hashsalt": "teleid"}):
        write_with(path, lambda fh: fig.savefig(fh, format=fmt, dpi=120, metadata=metadata), force=True)


# ------------------------------------------------------------------------------------- helpers


def _figure(figsize, nrows: int = 1, ncols: int = 1, **kw):
    """A constrained-layout Figure and its axes (not registered with pyplot)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _axes_from(ax, n: int, what: str) -> list:
    if isinstance(ax, np.ndarray):
        axes = list(ax.ravel())
    else:
        axes = list(ax) if isinstance(ax, Sequence) else [ax]
    if len(axes) != n:
        raise ParameterError(f"{what} draws on {n} axes; ax= holds {len(axes)}")
    return axes


def _plain(x: float) -> str:
    return f"{x:g}"


# Labels on a log axis: every decade; between decades 2 and 5 where the axis has room for them, and
# every integer mantissa where it has room for those (the room: the distance from 1 to 2, or from 9
# to 10, in a decade exceeds 1.35 labels with a gap, measured in the axis's own font).
_LOG_LABELS = ((1.0,), (1.0, 2.0, 5.0), tuple(float(m) for m in range(1, 10)))


def _log_label_room(axis) -> tuple[float, ...]:
    """The mantissas labelled on the log ``axis`` (:data:`_LOG_LABELS`), from its length and font."""
    import math

    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextToPath

    ax = axis.axes
    lo, hi = sorted(axis.get_view_interval())
    if not (lo > 0 and hi > lo and math.isfinite(hi / lo)):
        return _LOG_LABELS[0]
    decades = math.log10(hi / lo)
    box = ax.get_position() if ax.figure is None else ax.get_window_extent()
    length = box.width if axis is ax.xaxis else box.height
    per_decade = length / decades
    import matplotlib

    # the tick labels' own size (asking the axis for its labels would call this formatter again)
    size_pt = FontProperties(size=matplotlib.rcParams["xtick.labelsize" if axis is ax.xaxis
                                                      else "ytick.labelsize"]).get_size_in_points()
    dpi = ax.figure.dpi if ax.figure is not None else 100.0
    if axis is ax.xaxis:
        widest = max((_plain(10.0 ** k) for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)),
                     key=len)
        text_pt = TextToPath().get_text_width_height_descent(widest, FontProperties(size=size_pt), ismath=False)[0]
    else:
        text_pt = size_pt  # a line of text is its size tall
    size_px = text_pt * dpi / 72.0
    room = 1.35 * size_px + 3.6
    if math.log10(10 / 9) * per_decade >= room:
        return _LOG_LABELS[2]
    if math.log10(2) * per_decade >= room:
        return _LOG_LABELS[1]
    return _LOG_LABELS[0]


@functools.cache
def _plain_log_formatter_class():
    import math

    from matplotlib import ticker

    class PlainLogFormatter(ticker.Formatter):
        """Log tick labels as plain numbers (6, 20, 0.5): each decade, and between them where the axis
        has room (:func:`_log_label_room`)."""

        def __call__(self, x, pos=None):
            if not (x > 0 and math.isfinite(x)):
                return ""
            exponent = math.floor(math.log10(x) + 1e-9)
            mantissa = x / 10.0 ** exponent
            shown = _log_label_room(self.axis)
            return _plain(x) if any(abs(mantissa - m) <= 1e-6 * m for m in shown) else ""

    return PlainLogFormatter


def _plain_log_ticks(ax, which: str = "xy") -> None:
    """Plain tick labels on the log axes of ``ax`` (no 6x10^0): a tick at every decade, labelled, and
    labels between the decades where the axis has room."""
    from matplotlib import ticker

    cls = _plain_log_formatter_class()
    for name in which:
        axis = ax.xaxis if name == "x" else ax.yaxis
        if axis.get_scale() != "log":
            continue
        axis.set_major_locator(ticker.LogLocator(base=10.0, numticks=100))
        axis.set_minor_locator(ticker.LogLocator(base=10.0, subs=tuple(range(2, 10)), numticks=100))
        axis.set_major_formatter(cls())
        axis.set_minor_formatter(cls())


def _beside(ax, *, handles=None, ncol: int = 1, fontsize: float = 7):
    """The legend of ``ax`` beside it, right of the axes, where it covers no data, no bar and no label."""
    kw = {} if handles is None else {"handles": handles}
    return ax.legend(**kw, fontsize=fontsize, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                     ncol=ncol)


def _ratio_unit(numerator: str, denominator: str) -> str:
    """``m/N``, ``V/V``, ``rad/(N m)``: a compound unit in parentheses."""
    def wrap(u: str) -> str:
        return f"({u})" if any(c in u for c in " /*") else u

    return f"{wrap(numerator)}/{wrap(denominator)}"


def _check_units(units) -> tuple[str, str]:
    if isinstance(units, Mapping):
        units = (units.get("position"), units.get("force"))
    units = tuple(units)
    if len(units) != 2 or not all(isinstance(u, str) and u for u in units):
        raise ParameterError(f"units {units!r} must be two non-empty strings: (position unit, force unit)")
    return units[0], units[1]


def _wrap_rad(x):
    """Angles wrapped into [-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(x)))


def _wrap_label(text: str, width: int = 40) -> str:
    """Legend text broken into lines (a long reason must not widen the legend past its axes)."""
    return textwrap.fill(text, width, subsequent_indent="  ")


def _proxy(label: str, **kw):
    """A legend entry not drawn on any axes."""
    from matplotlib.lines import Line2D

    return Line2D([], [], label=label, **kw)


# ------------------------------------------------------------------------------------- Fig. 9


def excitation_plot(exc):
    """The excitation force against time.

    Parameters
    ----------
    exc : sysid.identification.excitation.Excitation
        Uses ``time_s`` [s] and ``force_n`` [N].
    """
    fig, axes = _figure((8, 3))
    ax = axes[0, 0]
    ax.plot(exc.time_s, exc.force_n, lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [N]")
    ax.set_title("Excitation")
    return fig


def record_plot(time_s, force_n, position_m):
    """The paper's Fig. 9: swept-sine force input and the motor position response against time.

    Parameters
    ----------
    time_s, force_n, position_m : (n,) array_like
        Time [s], force [N] and motor position [m] of one trial.
    """
    fig, axes = _figure((8, 5), 2, 1, sharex=True)
    a1, a2 = axes[:, 0]
    a1.plot(time_s, force_n, lw=0.5)
    a1.set_ylabel("force Ff [N]")
    a1.set_title("Swept sine input and master response (paper Fig. 9)")
    a2.plot(time_s, np.asarray(position_m) * 1e3, lw=0.7, color="C1")
    a2.set_ylabel("motor position xm [mm]")
    a2.set_xlabel("time [s]")
    return fig


# ------------------------------------------------------------------------------------- Fig. 10


@dataclass(frozen=True)
class ModelCurve:
    """A fitted model's response for :func:`fit_plot`, on the model's own (dense, log) grid.

    Attributes
    ----------
    label : str
        Legend text, e.g. ``"full model"``.
    f_hz : (m,) array_like or None
        Frequencies [Hz], ascending; e.g. ``np.geomspace(fr.f_hz[0], fr.f_hz[-1], 600)``.
    response : (m,) array_like of complex or None
        The model's response at ``f_hz`` in the log's units (position per force), as the fit
        compares it with the ETFE (e.g. :meth:`sysid.chain.Chain.response`).
    supported : bool
        False: the data do not support the model; it is not drawn, and the legend says so.
    reason : str
        Why it is not supported (e.g. the fit's ``message``), shown in the legend.
    """

    label: str
    f_hz: np.ndarray | None = None
    response: np.ndarray | None = None
    supported: bool = True
    reason: str = ""


def _model_curves(curves, fr) -> list[ModelCurve]:
    """ModelCurve objects, checked; a ``(label, response)`` pair is a response on ``fr.f_hz``."""
    out = []
    for c in curves:
        if not isinstance(c, ModelCurve):
            try:
                label, response = c
            except (TypeError, ValueError):
                raise ParameterError(f"model curve {c!r:.60} must be a ModelCurve or a (label, response) "
                                     "pair") from None
            c = ModelCurve(str(label), fr.f_hz, response)
        if c.supported:
            if c.f_hz is None or c.response is None:
                raise ParameterError(f"model curve {c.label!r}: a drawn model needs f_hz and response")
            f = np.asarray(c.f_hz, dtype=float)
            r = np.asarray(c.response, dtype=complex)
            if f.ndim != 1 or f.shape != r.shape or f.size < 2:
                raise ParameterError(f"model curve {c.label!r}: f_hz {f.shape} and response {r.shape} must be "
                                     "one-dimensional, of one length, at least 2 points")
            if np.any(f <= 0) or np.any(np.diff(f) <= 0):
                raise ParameterError(f"model curve {c.label!r}: f_hz must be positive and ascending (log axis)")
            c = ModelCurve(c.label, f, r, True, c.reason)
        out.append(c)
    return out


def _check_bands(bands) -> list[tuple[str, tuple[float, float]]]:
    out = []
    for b in bands:
        try:
            label, (lo, hi) = b
            lo, hi = float(lo), float(hi)
        except (TypeError, ValueError):
            raise ParameterError(f"fit band {b!r:.60} must be (label, (lo_hz, hi_hz))") from None
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo < hi):
            raise ParameterError(f"fit band {label!r}: {lo!r}-{hi!r} Hz must be finite with 0 <= lo < hi")
        out.append((str(label), (lo, hi)))
    return out


def display_phase_deg(f_hz, response, coherence, *, threshold: float = COHERENCE_THRESHOLD):
    """The phase :func:`fit_plot` draws: unwrapped over coherent bins, the rest wrapped near them.

    Parameters
    ----------
    f_hz : (n,) array_like
        Bin frequencies [Hz], ascending.
    response : (n,) array_like of complex
        The response whose phase is shown.
    coherence : (n,) array_like
        Coherence per bin (NaN: unknown).
    threshold : float
        A bin is coherent when its coherence is finite and at least this.

    Returns
    -------
    phase_deg : (n,) ndarray
        Phase [deg]; NaN where the response is not finite.
    coherent : (n,) ndarray of bool

    Notes
    -----
    The rule, chosen so that noise can never drag the axis away (an unwrap through incoherent bins
    accumulates a 360 deg step at every noisy sign flip: -11 000 deg on a noisy record):

    1. coherent bins: ``np.unwrap`` of their wrapped phase, taken in frequency order as one
       sequence (across gaps of incoherent bins), starting in [-180, 180] at the first;
    2. other finite bins: their wrapped phase moved by a multiple of 360 deg to lie within
       +-180 deg of the coherent curve, linearly interpolated at their frequency (held beyond its
       ends);
    3. no coherent bin at all: every phase wrapped into [-180, 180].

    The displayed phase therefore spans at most the coherent curve's range plus 180 deg either side.
    """
    f = np.asarray(f_hz, dtype=float)
    r = np.asarray(response, dtype=complex)
    coh = np.asarray(coherence, dtype=float)
    if not (f.shape == r.shape == coh.shape and f.ndim == 1):
        raise ParameterError(f"f_hz {f.shape}, response {r.shape} and coherence {coh.shape} must be one "
                             "length, one-dimensional")
    finite = np.isfinite(r)
    with np.errstate(invalid="ignore"):
        coherent = finite & np.isfinite(coh) & (coh >= threshold)
    wrapped = np.angle(np.where(finite, r, 0.0))
    phase = np.full(f.shape, np.nan)
    idx = np.flatnonzero(coherent)
    rest = np.flatnonzero(finite & ~coherent)
    if idx.size:
        phase[idx] = np.unwrap(wrapped[idx])
        if rest.size:
            ref = np.interp(f[rest], f[idx], phase[idx])
            phase[rest] = ref + _wrap_rad(wrapped[rest] - ref)
    else:
        phase[rest] = wrapped[rest]
    return np.degrees(phase), coherent


def _align_deg(f_model, phase_model_deg, f_data, phase_data_deg, coherent):
    """The model's unwrapped phase moved by a multiple of 360 deg onto the data's displayed branch."""
    sel = coherent & (f_data >= f_model[0]) & (f_data <= f_model[-1])
    if sel.any():
        diff = phase_data_deg[sel] - np.interp(f_data[sel], f_model, phase_model_deg)
        k = np.round(np.median(diff) / 360.0)
    else:
        k = -np.round(phase_model_deg[0] / 360.0)
    return phase_model_deg + 360.0 * k


def _phase_ticks(ax) -> None:
    from matplotlib import ticker

    lo, hi = ax.get_ylim()
    step = 90.0 * max(1, int(np.ceil((hi - lo) / 720.0)))
    ax.yaxis.set_major_locator(ticker.MultipleLocator(step))


def fit_plot(
    fr,
    curves=(),
    *,
    units=("m", "N"),
    db: bool = False,
    bands=(),
    coherence_threshold: float = COHERENCE_THRESHOLD,
    title: str = "Master frequency response and fitted models (paper Fig. 10)",
    ax=None,
):
    """The paper's Fig. 10: ETFE magnitude, phase and coherence against log frequency, with the models.

    Parameters
    ----------
    fr : sysid.frequency_response.FrequencyResponse
        The ETFE: ``f_hz``, ``raw_response`` (dots) with ``uncertainty`` (shaded, +-1 sigma),
        ``response``/``magnitude`` (smoothed, line), ``coherence`` (bottom panel); its
        ``output_kind`` names what the log measured (a velocity or acceleration ETFE is drawn as
        the position it was converted to, and the legend says so).
    curves : sequence of ModelCurve
        The fitted models, each on its own grid. Unsupported ones are not drawn; the legend reads
        ``"<label>: not supported (<reason>)"``. A ``(label, response)`` pair is accepted too: a
        response already evaluated at ``fr.f_hz``.
    units : (str, str) or mapping
        The log's position and force units, e.g. ``("m", "N")``, ``("m", "A")``, ``("rad", "N m")``
        (MODEL.json's ``units`` section works too); the magnitude axis reads position/force.
    db : bool
        Magnitude in dB re 1 position unit per force unit instead of absolute (log axis).
    bands : sequence of (str, (float, float))
        Fit bands, e.g. ``[("full-model fit band", full.band_hz), ("reduced-model fit band",
        reduced.band_hz)]`` [Hz]: the narrowest shaded, each other one marked by dashed lines at its
        edges (two translucent shades over each other would show a colour neither legend swatch has).
    coherence_threshold : float
        Bins below it are not unwrapped (:func:`display_phase_deg`, which states the rule).
    title : str
    ax : sequence of 3 Axes, optional
        Magnitude, phase and coherence axes to draw on (a new figure otherwise).

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    Where ``|raw| - uncertainty`` is not positive the band's lower edge is drawn a decade below the
    estimate (a log axis has no zero): the magnitude there is compatible with none.
    """
    unit = _ratio_unit(*_check_units(units))
    what = etfe_label(fr.output_kind)
    models = _model_curves(curves, fr)
    bands = _check_bands(bands)
    if ax is None:
        fig, axes = _figure((10.5, 8.5), 3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2, 1.2]})
        a1, a2, a3 = axes[:, 0]
    else:
        a1, a2, a3 = _axes_from(ax, 3, "fit_plot")
        fig = a1.figure
    mag = _magnitude_scale(db)
    plot = a1.semilogx if db else a1.loglog
    f = np.asarray(fr.f_hz, dtype=float)
    _etfe_magnitude(a1, plot, mag, fr, what)
    ph, coherent = display_phase_deg(f, fr.response, fr.coherence, threshold=coherence_threshold)
    a2.semilogx(f[coherent], ph[coherent], "-", lw=1.2, color="k",
                label=f"ETFE, coherence ≥ {coherence_threshold:g} (unwrapped across these bins)")
    if np.any(~coherent & np.isfinite(ph)):
        a2.semilogx(f[~coherent], ph[~coherent], ".", ms=2, color="0.6",
                    label=f"ETFE, coherence < {coherence_threshold:g} (wrapped to within 180° of the curve)")
    extra = _draw_models(plot, a2, mag, models, f, ph, coherent)
    _coherence_panel(a3, fr.coherence, f, coherence_threshold)
    _draw_bands((a1, a2, a3), bands)
    a1.set_ylabel(f"magnitude |Xm/Ff| [dB re 1 {unit}]" if db else f"magnitude |Xm/Ff| [{unit}]")
    a1.set_title(title)
    handles, labels = a1.get_legend_handles_labels()
    for handle, label in zip(handles, labels):
        handle.set_label(_wrap_label(label))
    _beside(a1, handles=handles + extra)
    a2.set_ylabel("phase of Xm/Ff [deg]")
    _beside(a2)
    _phase_ticks(a2)
    a3.set_ylabel("coherence [-]")
    a3.set_xlabel("frequency [Hz]")
    _beside(a3)
    for a in (a1, a2, a3):
        a.grid(True, which="both", lw=0.3, alpha=0.5)
        _plain_log_ticks(a)
    return fig


def _draw_bands(axes, bands) -> None:
    """The fit bands: the narrowest shaded (one translucent colour, never over another, so the shade is
    its legend swatch), each wider one as dashed lines at its edges."""
    order = sorted(range(len(bands)), key=lambda j: bands[j][1][1] - bands[j][1][0])
    for rank, j in enumerate(order):
        label, (lo, hi) = bands[j]
        color = BAND_COLORS[j % len(BAND_COLORS)]
        for a in axes:
            shown = a is axes[0]
            if rank == 0:
                a.axvspan(lo, hi, color=color, alpha=0.15, lw=0, zorder=0,
                          label=f"{label} {lo:.3g}-{hi:.4g} Hz (shaded)" if shown else None)
            else:
                a.axvline(lo, color=color, lw=1.2, ls="--", zorder=0.5,
                          label=f"{label} {lo:.3g}-{hi:.4g} Hz (between the dashed lines)" if shown else None)
                a.axvline(hi, color=color, lw=1.2, ls="--", zorder=0.5)


def etfe_label(output_kind: str) -> str:
    """What a log's ETFE is called in a legend: ``"ETFE"`` for a position log, ``"velocity ETFE,
    converted to position"`` (or acceleration) otherwise, as the fit and verify divide it by (jw)^n."""
    check_output_kind(output_kind)
    return "ETFE" if output_kind == "position" else f"{output_kind} ETFE, converted to position"


def _magnitude_scale(db: bool):
    """The magnitude as drawn: itself on a log axis, or 20 log10 of it in dB."""
    def mag(x):
        x = np.asarray(x, dtype=float)
        if not db:
            return x
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(x)

    return mag


def _etfe_magnitude(a1, plot, mag, fr, what: str) -> None:
    """The raw ETFE (dots) with its +-1 sigma band and the smoothed one (line)."""
    f = np.asarray(fr.f_hz, dtype=float)
    raw = np.abs(np.asarray(fr.raw_response))
    u = np.asarray(fr.uncertainty, dtype=float)
    lower = np.where(raw - u > 0, raw - u, raw / 10.0)
    a1.fill_between(f, mag(lower), mag(raw + u), color="0.82", lw=0, label=f"{what} ±1σ (unsmoothed)")
    plot(f, mag(raw), ".", ms=2, color="0.45", label=f"{what} (unsmoothed)")
    plot(f, mag(fr.magnitude), "-", lw=1.2, color="k", label=f"{what} ({fr.smooth_bins}-bin smoothing)")


def _draw_models(plot, a2, mag, models, f, ph, coherent) -> list:
    """Each supported model's magnitude and phase (on the data's branch); the legend proxies of the others."""
    extra = []
    for i, c in enumerate(models):
        color = f"C{i}"
        if not c.supported:
            why = f" ({c.reason})" if c.reason else ""
            extra.append(_proxy(_wrap_label(f"{c.label}: not supported{why}"), ls="none", color=color))
            continue
        fm = np.asarray(c.f_hz, dtype=float)
        resp = np.asarray(c.response, dtype=complex)
        plot(fm, mag(np.abs(resp)), "--", lw=1.3, color=color, label=c.label)
        pm = _align_deg(fm, np.degrees(np.unwrap(np.angle(resp))), f, ph, coherent)
        a2.semilogx(fm, pm, "--", lw=1.3, color=color, label=c.label)
    return extra


def _coherence_panel(a3, coherence, f, threshold: float) -> None:
    coh = np.asarray(coherence, dtype=float)
    if np.any(np.isfinite(coh)):
        a3.semilogx(f, coh, "-", lw=0.8, color="k", label="coherence")
    else:
        a3.text(0.5, 0.5, "coherence unknown (one record, no smoothing)", transform=a3.transAxes,
                ha="center", va="center", fontsize=8)
        a3.set_xscale("log")
    a3.axhline(threshold, color="C3", lw=0.8, ls=":", label=f"unwrap threshold {threshold:g}")
    a3.set_ylim(0.0, 1.05)


# ------------------------------------------------------------------------------------- Fig. 11


def _loop_arrays(stability):
    """(f_hz, L1 standard, L1 cancellation) carried by a StabilityReport, or None."""
    names = ("f_hz", "loop_standard", "loop_cancellation")
    if stability is None or not all(getattr(stability, n, None) is not None for n in names):
        return None
    return tuple(np.asarray(getattr(stability, n)) for n in names)


def cancellation_plot(result, *, units=("m", "N"), output_kind: str = "position", loop: bool | None = None,
                      ax=None):
    """The paper's Fig. 11: magnitude of the raw and the cancelled master response, data and model.

    Parameters
    ----------
    result : sysid.cancellation.verify.VerifyResult
        Uses ``f_hz``, ``etfe_raw``, ``etfe_cancelled``, ``attenuation_data``, ``model_f_hz``,
        ``model_raw_grid``, ``model_cancelled_grid``, ``band_hz``, ``band_source``,
        ``structural_hz`` and, for the loop-gain panels, ``stability``.
    units : (str, str) or mapping
        The log's position and force units (e.g. ``("m", "A")`` for a current-driven rig), as
        ``teleid verify`` read them: the responses are position per force in these units.
    output_kind : {"position", "velocity", "acceleration"}
        What the log measured; a velocity or acceleration log's ETFEs are drawn as the position
        they were converted to, and the legend says so.
    loop : bool, optional
        Add the loop gain |lam L1| and its phase (Eq. 1 and Eq. 6, as :func:`loop_gain_plot`) below.
        None: when ``result.stability`` carries the loop's arrays (``f_hz``, ``loop_standard``,
        ``loop_cancellation``: L1 per unit gain).
    ax : sequence of 2 (or, with the loop, 4) Axes, optional

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    The lower panel is the attenuation factor A = |Gf| / |Gf - Ghat| (data and model), the ratio of
    the loop gains of Eq. 1 and Eq. 6 at equal mu, lam and Gs. Missing model curves (MODEL.json
    without a full model) are named in the legend, not drawn.
    """
    unit = _ratio_unit(*_check_units(units))
    what = etfe_label(output_kind)  # checked before anything is drawn
    r = result
    arrays = _loop_arrays(r.stability)
    if loop is None:
        loop = arrays is not None
    if loop and arrays is None:
        raise ParameterError("the loop-gain panels need result.stability with f_hz, loop_standard and "
                             "loop_cancellation (verify with a testbed)")
    n = 4 if loop else 2
    if ax is None:
        ratios = [3, 2, 2, 1.5] if loop else [3, 2]
        fig, axes = _figure((10.5, 10.5 if loop else 6.5), n, 1, sharex=True, gridspec_kw={"height_ratios": ratios})
        panels = list(axes[:, 0])
    else:
        panels = _axes_from(ax, n, "cancellation_plot")
        fig = panels[0].figure
    a1, a2 = panels[:2]

    have_model = bool(np.any(np.isfinite(r.model_raw_grid)))
    raw = "raw position" if output_kind == "position" else f"raw {what}"
    a1.loglog(r.f_hz, np.abs(r.etfe_raw), ".", ms=2, color="C0", alpha=0.6, label=f"data: {raw}")
    a1.loglog(r.f_hz, np.abs(r.etfe_cancelled), ".", ms=2, color="C3", alpha=0.6,
              label="data: with cancellation")
    a2.loglog(r.f_hz, r.attenuation_data, ".", ms=2, color="C2", alpha=0.6, label="data")
    extra1, extra2 = [], []
    if have_model:
        a1.loglog(r.model_f_hz, np.abs(r.model_raw_grid), "-", color="C0", lw=1.2, label="full model")
        a1.loglog(r.model_f_hz, np.abs(r.model_cancelled_grid), "-", color="C3", lw=1.2,
                  label="full model with cancellation")
        with np.errstate(divide="ignore", invalid="ignore"):
            a2.loglog(r.model_f_hz, np.abs(r.model_raw_grid) / np.abs(r.model_cancelled_grid), "-",
                      color="k", lw=1.0, label="model")
    else:
        extra1.append(_proxy("full model: not available (MODEL.json holds none)", ls="none"))
        extra2.append(_proxy("model: not available", ls="none"))
    a2.axhline(1.0, color="0.5", lw=0.8, ls=":", label="no attenuation")
    a1.set_ylabel(f"|Xm/Ff| [{unit}]")
    a1.set_title("Induced master motion with and without cancellation (paper Fig. 11)")
    a2.set_ylabel("attenuation |Gf| / |Gf - Ĝf| [-]")

    lo, hi = r.band_hz
    for j, a in enumerate(panels):
        a.axvspan(lo, hi, color="0.9", zorder=0,
                  label=_wrap_label(f"band of interest {lo:.3g}-{hi:.4g} Hz ({r.band_source})") if j < 2 else None)
        if r.structural_hz:
            a.axvline(r.structural_hz, color="0.5", lw=0.8, ls="--",
                      label=f"structural mode {r.structural_hz:.4g} Hz" if j < 2 else None)
    if loop:
        f, Ls, Lc = arrays
        # The ETFE's frequency range, where Fig. 11 has data (the loop's crossovers lie within it).
        shown = (f >= r.f_hz[0]) & (f <= r.f_hz[-1])
        _loop_bode(panels[2], panels[3], f[shown], Ls[shown], Lc[shown], r.stability.margins_standard.lam,
                   r.stability)
    panels[-1].set_xlabel("frequency [Hz]")
    for a, extra in zip(panels, [extra1, extra2] + [[]] * (n - 2)):
        handles, labels = a.get_legend_handles_labels()
        for handle, label in zip(handles, labels):
            handle.set_label(_wrap_label(label))
        _beside(a, handles=handles + extra)
        a.grid(True, which="both", lw=0.3, alpha=0.5)
        _plain_log_ticks(a)
    return fig


# ------------------------------------------------------------------------------------- loop gain


def _check_loop(f_hz, loop_standard, loop_cancellation, lam, stability):
    f = np.asarray(f_hz, dtype=float)
    Ls = np.asarray(loop_standard, dtype=complex)
    Lc = np.asarray(loop_cancellation, dtype=complex)
    if not (f.ndim == 1 and f.shape == Ls.shape == Lc.shape and f.size >= 2):
        raise ParameterError(f"f_hz {f.shape}, loop_standard {Ls.shape} and loop_cancellation {Lc.shape} must "
                             "be one-dimensional, of one length, at least 2 points")
    if np.any(f < 0) or np.any(np.diff(f) <= 0):
        raise ParameterError("f_hz must be non-negative and ascending")
    lam = float(lam)
    if not (np.isfinite(lam) and lam > 0):
        raise ParameterError(f"lambda {lam!r} must be positive and finite")
    if stability is not None:
        for m in (stability.margins_standard, stability.margins_cancellation):
            if abs(m.lam - lam) > 1e-9 * lam:
                raise ParameterError(f"the margins were computed at lambda {m.lam:g}, not at {lam:g}")
    return f, Ls, Lc, lam


def _loops(stability):
    """(name, colour, margins, lambda_max, frequency of lambda_max) of both loops (None without a report)."""
    s = stability
    return [
        ("standard (Eq. 1)", "C0", None if s is None else s.margins_standard,
         None if s is None else s.lambda_max_standard, None if s is None else s.frequency_standard_hz),
        ("cancellation (Eq. 6)", "C3", None if s is None else s.margins_cancellation,
         None if s is None else s.lambda_max_cancellation, None if s is None else s.frequency_cancellation_hz),
    ]


def _margin_text(m, lam_max) -> str:
    parts = []
    if m is not None:
        gm = "inf" if not np.isfinite(m.gain_margin) else f"{m.gain_margin:.3g}"
        parts.append(f"GM {gm}")
        if np.isfinite(m.phase_margin_deg):
            parts.append(f"PM {m.phase_margin_deg:.3g}° at {m.crossover_hz:.3g} Hz")
    if lam_max is not None and np.isfinite(lam_max):
        parts.append(f"λmax {lam_max:.3g}")
    return f": {', '.join(parts)}" if parts else ""


def _loop_bode(a_mag, a_ph, f, Ls, Lc, lam, stability) -> None:
    """|lam L1| and its phase for both loops, with the gain and phase margins marked."""
    pos = f > 0
    for (name, color, m, lam_max, f180), L in zip(_loops(stability), (Ls, Lc)):
        L = lam * L[pos]
        fp = f[pos]
        a_mag.loglog(fp, np.abs(L), "-", lw=1.1, color=color, label=f"{name}{_margin_text(m, lam_max)}")
        phase = np.degrees(np.unwrap(np.angle(L)))
        phase -= 360.0 * np.round(phase[0] / 360.0)  # start in [-180, 180]
        a_ph.semilogx(fp, phase, "-", lw=1.1, color=color, label=name)
        if m is None:
            continue
        if np.isfinite(m.gain_margin) and f180 is not None and np.isfinite(f180) and f180 > 0:
            # At the phase crossover |lam L1| = 1/GM: the gain margin is the gap up to 1.
            a_mag.plot([f180, f180], [1.0 / m.gain_margin, 1.0], "-", color=color, lw=2.5, alpha=0.7)
            a_mag.plot([f180], [1.0 / m.gain_margin], "v", color=color, ms=5)
        if np.isfinite(m.phase_margin_deg) and np.isfinite(m.crossover_hz) and m.crossover_hz > 0:
            pc = float(np.interp(m.crossover_hz, fp, phase))
            ref = 180.0 * (2.0 * np.round((pc + 180.0) / 360.0) - 1.0)  # the nearest odd multiple of 180
            a_ph.plot([m.crossover_hz, m.crossover_hz], [ref, pc], "-", color=color, lw=2.5, alpha=0.7)
            a_ph.plot([m.crossover_hz], [pc], "o", color=color, ms=4)
    a_mag.axhline(1.0, color="k", lw=0.7, ls=":", label="|λ L1| = 1")
    a_mag.set_ylabel(f"loop gain |λ L1| at λ = {lam:g} [-]")
    lo, hi = a_ph.get_ylim()
    odd = [y for y in 360.0 * np.arange(np.floor(lo / 360.0), np.ceil(hi / 360.0) + 1) - 180.0 if lo <= y <= hi]
    for j, y in enumerate(odd):
        a_ph.axhline(y, color="k", lw=0.7, ls=":", label="-180 deg (mod 360)" if j == 0 else None)
    a_ph.set_ylim(lo, hi)
    a_ph.set_ylabel("phase of λ L1 [deg]")
    _phase_ticks(a_ph)


def loop_gain_plot(f_hz, loop_standard, loop_cancellation, lam: float, *, stability=None, ax=None):
    """The contact loop's gain without (Eq. 1) and with cancellation (Eq. 6): Bode and Nyquist.

    Parameters
    ----------
    f_hz : (n,) array_like
        Frequencies [Hz], ascending from 0 (DC) to Nyquist, dense enough for the resonances, e.g.
        :func:`sysid.teleoperation.internal_loop.default_grid` as
        :func:`sysid.cancellation.verify.stability` uses.
    loop_standard, loop_cancellation : (n,) array_like of complex
        L1(e^{jwT}) per unit force-feedback gain of the standard and of the cancelling loop, from
        :func:`sysid.teleoperation.internal_loop.contact_loop_response` (without and with
        ``Compensation(cancel_ba=...)``).
    lam : float
        The force-feedback gain drawn (lam L1), the one the margins were computed at.
    stability : sysid.cancellation.verify.StabilityReport, optional
        Its margins (``margins_standard``, ``margins_cancellation`` at ``lam``) and limits
        (``lambda_max_*``, ``frequency_*_hz``) are marked; without it only the loci are drawn.
    ax : sequence of 3 Axes, optional
        Bode magnitude, Bode phase and Nyquist axes.

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    The loop closes unstably when lam L1 reaches -1, i.e. L1 = -1/lam (the Nyquist point). The gain
    margin GM = lam_max/lam shows as the gap between |lam L1| = 1/GM and 1 at the phase crossover,
    and on the Nyquist plot as the locus's crossing of the negative real axis at -1/GM; the phase
    margin as the gap between the phase and -180 deg (mod 360) where |lam L1| = 1.
    """
    f, Ls, Lc, lam = _check_loop(f_hz, loop_standard, loop_cancellation, lam, stability)
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(11, 6), layout="constrained")
        grid = fig.add_gridspec(2, 2, width_ratios=[3, 2])
        a_mag = fig.add_subplot(grid[0, 0])
        a_ph = fig.add_subplot(grid[1, 0], sharex=a_mag)
        a_ny = fig.add_subplot(grid[:, 1])
    else:
        a_mag, a_ph, a_ny = _axes_from(ax, 3, "loop_gain_plot")
        fig = a_mag.figure
    _loop_bode(a_mag, a_ph, f, Ls, Lc, lam, stability)
    a_mag.set_title(f"Contact loop gain at λ = {lam:g}")
    a_ph.set_xlabel("frequency [Hz]")

    reach = NYQUIST_WINDOW
    for (name, color, m, _, _), L in zip(_loops(stability), (Ls, Lc)):
        L = lam * L
        a_ny.plot(L.real, L.imag, "-", lw=1.0, color=color, label=name)
        a_ny.plot(L.real, -L.imag, ":", lw=0.6, color=color)
        if m is not None and np.isfinite(m.gain_margin) and m.gain_margin > 0:
            a_ny.plot([-1.0 / m.gain_margin], [0.0], "v", color=color, ms=6,
                      label=f"{name.split()[0]}: crossing at -1/GM = {-1.0 / m.gain_margin:.3g}")
            reach = max(reach, 1.3 / m.gain_margin)
    t = np.linspace(0, 2 * np.pi, 361)
    a_ny.plot(np.cos(t), np.sin(t), color="0.6", lw=0.6, ls="--", label="|λ L1| = 1")
    a_ny.plot([-1.0], [0.0], "k+", ms=10, mew=1.5, label=f"-1 (L1 = -1/λ = {-1.0 / lam:.3g})")
    reach = min(reach, 10.0)
    a_ny.set_xlim(-reach, reach)
    a_ny.set_ylim(-reach, reach)
    a_ny.set_aspect("equal", adjustable="box")
    a_ny.axhline(0, color="0.8", lw=0.5)
    a_ny.axvline(0, color="0.8", lw=0.5)
    a_ny.set_xlabel("Re λ L1 [-]")
    a_ny.set_ylabel("Im λ L1 [-]")
    a_ny.set_title("Nyquist (dotted: negative frequencies)", fontsize=9)
    for a in (a_mag, a_ph, a_ny):
        a.legend(fontsize=7, loc="best")
        a.grid(True, which="both", lw=0.3, alpha=0.5)
        _plain_log_ticks(a)
    return fig


# ------------------------------------------------------------------------------------- Fig. 12


def contact_plot(trace, names, *, window_s: float | None = None, ax=None):
    """The paper's Fig. 12: slave position at hard contact, one run per controller, each at its gain.

    Parameters
    ----------
    trace : sysid.trace.Trace
        A batch of runs with ``slave_position_m``; ``lam`` holds each run's gain (they may differ,
        e.g. the standard controller at its predicted limit and cancellation at three times it),
        ``fault`` marks runs that went to the safe state.
    names : sequence of str
        The controller of each run (``trace.names``).
    window_s : float, optional
        Seconds shown in panel (a) from 50 ms before the first touch (default: to the end).
    ax : sequence of 1 + len(names) Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
        (a) every run, position beyond the wall in mm, from before the first touch; (b), (c), ...:
        one run each during the press and hold (from ``trace.hold_start_s``), in micrometres on a
        common scale, where the contact loop's oscillation shows.
    """
    names = [str(n) for n in names]
    t = np.asarray(trace.time_s, dtype=float)
    xs = np.asarray(trace["slave_position_m"], dtype=float)
    if xs.ndim != 2 or xs.shape[0] != len(names):
        raise ParameterError(f"{len(names)} name(s) for a trace of {xs.shape[0]} run(s)")
    lam = np.broadcast_to(np.asarray(trace.lam, dtype=float), (len(names),))
    if window_s is not None and not (np.isfinite(window_s) and window_s > 0):
        raise ParameterError(f"window_s {window_s!r} must be positive")
    wall = float(trace.wall_m)
    n = len(names)
    if ax is None:
        fig, axes = _figure((10.5, 2.6 + 2.0 * n), 1 + n, 1, gridspec_kw={"height_ratios": [1.5] + [1] * n})
        panels = list(axes[:, 0])
        for a in panels[2:]:  # each its own scale: a bounce in mm beside an oscillation in um
            a.sharex(panels[1])
    else:
        panels = _axes_from(ax, 1 + n, "contact_plot")
        fig = panels[0].figure

    touched = [np.flatnonzero(xs[i] > wall) for i in range(n)]
    first = min((tt[0] for tt in touched if tt.size), default=0)
    t0 = max(t[first] - 0.05, t[0])
    t1 = t[-1] if window_s is None else t0 + window_s
    sel = (t >= t0) & (t <= t1)
    hold = t >= trace.hold_start_s if trace.hold_start_s < t[-1] else sel
    fault = np.broadcast_to(np.asarray(getattr(trace, "fault", False), dtype=bool), (n,))

    def label(i):
        return f"{names[i]}, λ = {lam[i]:.3g}" + (" (safe state)" if fault[i] else "")

    a = panels[0]
    for i in range(n):
        a.plot(t[sel], (xs[i, sel] - wall) * 1e3, lw=0.9, color=f"C{i}", label=label(i))
    a.axhline(0.0, color="k", lw=0.6, ls="--", label="wall (above: in contact)")
    if t0 < trace.hold_start_s < t1:
        a.axvline(trace.hold_start_s, color="0.5", lw=0.7, ls=":", label="hand's path stops (hold)")
    a.set_xlabel("time [s]")
    a.set_ylabel("slave position - wall [mm]")
    a.set_title(f"(a) Slave at hard contact{_compared(names)} (paper Fig. 12)", loc="left", fontsize=10)
    for i, a in enumerate(panels[1:]):
        a.plot(t[hold], (xs[i, hold] - wall) * 1e6, lw=0.7, color=f"C{i}", label=label(i))
        a.axhline(0.0, color="k", lw=0.6, ls="--", label="wall (above: in contact)")
        a.set_ylabel("position - wall [µm]")
        a.set_title(f"({chr(ord('b') + i)}) {names[i]}, λ = {lam[i]:.3g}: press and hold",
                    loc="left", fontsize=9)
    panels[-1].set_xlabel("time [s]")
    for a in panels:
        _beside(a)
        a.grid(True, lw=0.3, alpha=0.5)
    return fig


def _compared(names) -> str:
    """What Fig. 12 compares, in its title: with and without cancellation only when both are drawn."""
    cancels = [nm for nm in names if nm.startswith("cancellation")]
    if cancels and len(cancels) < len(names):
        return ", with and without cancellation"
    if len(names) == 1:
        return f", {names[0]}"
    return ", " + ", ".join(names[:-1]) + f" and {names[-1]}"


# ------------------------------------------------------------------------------------- gain sweep


def sweep_plot(result, *, ax=None):
    """Largest stable gain per compensator, predicted beside simulated, the transparency it costs and,
    after a delay sweep, the stable gain against the communication delay.

    Parameters
    ----------
    result : sysid.teleoperation.controller_study.StudyResult
        A study with a sweep (``run-controller --sweep``): ``sweep`` (the simulated limits, how the
        first unstable run failed), ``predicted`` (the linear compensators' limits), and, when
        present, ``transparency`` at ``request.transparency_lambda`` for panel (b) and
        ``delay_sweep`` for panel (c) (:func:`delay_plot`).
    ax : sequence of Axes, optional
        One per panel: (a), then (b) with the transparency, then (c) with the delay sweep.

    Returns
    -------
    matplotlib.figure.Figure
    """
    res = getattr(result, "sweep", None)
    if res is None:
        raise ParameterError("the study has no sweep: sweep_plot draws the result of run-controller --sweep")
    names = list(result.names)
    transp, delays = result.transparency, result.delay_sweep
    n_panels = 1 + (transp is not None) + (delays is not None)
    if ax is None:
        fig, axes = _figure((max(9.5, 1.6 * len(names) + 4.5), 4.0 * n_panels + 0.5), n_panels, 1)
        panels = list(axes[:, 0])
    else:
        panels = _axes_from(ax, n_panels, "sweep_plot")
        fig = panels[0].figure
    _limits_panel(panels[0], result, names)
    if transp is not None:
        _transparency_panel(panels[1], transp, names, result.request.transparency_lambda)
    if delays is not None:
        delay_plot(result, ax=panels[-1], label="(c)")
    return fig


def _limit_words(result, name: str) -> str:
    """The tick label of a compensator in panel (a): its name, the simulated and predicted limits, and
    how the first unstable gain failed (or that none of the sweep did)."""
    res = result.sweep
    sim, censored, fl = res.lambda_max[name], res.censored[name], res.failure.get(name)
    if name not in result.predicted:
        pred = "no linear prediction"
    else:
        p = result.predicted[name].lambda_max
        pred = f"predicted {p:.3g}" if np.isfinite(p) else "predicted: no limit"
    lines = [name, ("none stable" if not np.isfinite(sim) else f"{sim:.3g}{'+' if censored else ''}") + f" ({pred})"]
    if fl is not None:
        how = fl.mode + (f", {fl.frequency_hz:.0f} Hz" if np.isfinite(fl.frequency_hz) else "")
        lines.append(f"fails at λ {fl.lam:g}: {how}")
    elif censored:
        lines.append(f"stable to the sweep's end ({res.lam_grid[-1]:g})")
    return "\n".join(textwrap.fill(line, 22) for line in lines)


def _limits_panel(a, result, names) -> None:
    """Panel (a) of :func:`sweep_plot`: predicted beside simulated largest stable gain; the figures and
    how each first unstable gain failed are written under the bars (:func:`_limit_words`), where no
    text can cover a bar."""
    res = result.sweep
    sim = np.array([res.lambda_max[nm] for nm in names], dtype=float)
    pred = np.array([result.predicted[nm].lambda_max if nm in result.predicted else np.nan for nm in names])
    x = np.arange(len(names))
    w = 0.38
    top = np.nanmax(np.concatenate([sim, pred[np.isfinite(pred)], [f.lam for f in res.failure.values()], [1.0]]))
    a.bar(x - w / 2, np.where(np.isfinite(pred), pred, 0.0), w, color="0.75", hatch="//", edgecolor="0.4",
          label="predicted (linear loop)")
    a.bar(x + w / 2, np.nan_to_num(sim, nan=0.0), w, color="C0", label="simulated (largest stable gain of the sweep)")
    failed = [(x[i] + w / 2, res.failure[nm].lam) for i, nm in enumerate(names) if nm in res.failure]
    if failed:
        fx, fy = zip(*failed)
        a.plot(fx, fy, "x", color="C3", ms=7, mew=1.5, ls="none", label="first unstable gain (mode below the bars)")
    grid = res.lam_grid
    a.axhline(grid[-1], color="0.5", lw=0.7, ls=":", label=f"sweep {grid[0]:g} to {grid[-1]:g}")
    a.set_xticks(x, [_limit_words(result, nm) for nm in names], fontsize=7)
    a.set_xlabel("compensator: simulated limit (predicted), how the next gain fails")
    a.set_ylim(0, 1.25 * top)
    a.set_ylabel("largest stable gain λmax [-]")
    a.set_title("(a) Stable force-feedback gain per compensator (simulated, predicted)", loc="left", fontsize=10)
    _beside(a)
    a.grid(True, axis="y", lw=0.3, alpha=0.5)


def _transparency_panel(b, transp, names, lam_t) -> None:
    """Panel (b) of :func:`sweep_plot`: the transparency at the common gain, in per cent."""
    keys = [("tracking_rms_error_ratio", "tracking rms error / rms motion"),
            ("felt_hf_share", "felt high-frequency force share"),
            ("displayed_hf_share", "displayed high-frequency force share")]
    x = np.arange(len(names))
    w3 = 0.8 / len(keys)
    for j, (key, text) in enumerate(keys):
        vals = np.array([getattr(transp[nm], key) for nm in names], dtype=float) * 100.0
        pos = x - 0.4 + w3 * (j + 0.5)
        b.bar(pos, np.nan_to_num(vals, nan=0.0), w3, color=f"C{j + 1}", label=text)
        for q, v in zip(pos, vals):
            if not np.isfinite(v):
                b.text(q, 0.0, "n/a", ha="center", va="bottom", fontsize=7)
    b.set_xticks(x, names)
    b.set_xlabel("compensator")
    b.set_ylabel("share [%]")
    b.set_ylim(0, 1.1 * max(100.0, b.get_ylim()[1]))
    b.set_title(f"(b) Transparency at λ = {lam_t:g}", loc="left", fontsize=10)
    for h in b.get_legend_handles_labels()[0]:
        h.set_label(_wrap_label(h.get_label()))
    _beside(b)
    b.grid(True, axis="y", lw=0.3, alpha=0.5)


def delay_plot(result, *, ax=None, label: str = ""):
    """Each compensator's largest stable gain against the communication delay, simulated beside predicted.

    Parameters
    ----------
    result : sysid.teleoperation.controller_study.StudyResult
        With a ``delay_sweep`` (``run-controller --delay-sweep``).
    ax : Axes, optional
    label : str
        A panel label before the title, e.g. "(c)".

    Returns
    -------
    matplotlib.figure.Figure
        One line per compensator (solid: simulated, open marker at the sweep's top where every gain
        was stable; dashed: the linear loop's prediction, for the linear compensators).
    """
    ds = getattr(result, "delay_sweep", None)
    if ds is None:
        raise ParameterError("the study has no delay sweep: delay_plot draws run-controller --delay-sweep's result")
    if ax is None:
        fig, axes = _figure((10.0, 4.5))
        ax = axes[0, 0]
    fig = ax.figure
    d = np.asarray(ds.delay_ms, dtype=float)
    for i, nm in enumerate(result.names):
        sim = np.array(ds.lambda_max[nm], dtype=float)
        ax.plot(d, sim, "o-", color=f"C{i}", ms=4, lw=1.2, label=f"{nm} (simulated)")
        cens = np.array(ds.censored[nm], dtype=bool)
        if cens.any():
            ax.plot(d[cens], sim[cens], "^", color=f"C{i}", ms=8, mfc="w")
        if nm in ds.predicted:
            ax.plot(d, np.array(ds.predicted[nm], dtype=float), "--", color=f"C{i}", lw=0.9,
                    label=f"{nm} (predicted)")
    top = result.sweep.lam_grid[-1] if result.sweep is not None else None
    if top is not None:
        ax.axhline(top, color="0.5", lw=0.7, ls=":", label="top of the gain sweep (▲: stable to it)")
    ax.set_xlabel("communication delay each way [ms]")
    ax.set_ylabel("largest stable gain λmax [-]")
    ax.set_yscale("log")
    _plain_log_ticks(ax, "y")
    ax.set_title(f"{label + ' ' if label else ''}Stable gain against the communication delay", loc="left",
                 fontsize=10)
    _beside(ax)  # beside: the lines fill the axes
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    return fig
