"""What a figure must not do, checked on the figure as matplotlib's renderer lays it out.

:func:`figure_problems` draws a figure with the Agg renderer and lists, one line each:

* a legend or a text (an annotation, a title, an axis or tick label) that overlaps a bar, a
  labelled line's or band's data, another legend or another text; a legend outside the figure or
  wider than its axes;
* a translucent labelled patch that overlaps another translucent patch (where they overlap the
  colour drawn is neither legend swatch);
* a legend swatch whose colour is not that of the artist it names;
* a log axis without a label at each decade in view, or without labels between two decades where
  the axis has room for them (:func:`room_between_decades`; an axis within one decade then needs two
  labels at least).

Bars are the rectangles of the axes' bar containers; labelled data are the lines and collections
whose label does not start with ``_`` (the legend names them), in display coordinates. A bar's own
value label inside it is not an overlap (none is drawn now, but the rule stays exact).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["figure_problems", "room_between_decades"]

# Pixels of slack: two boxes that touch within this are not overlapping (antialiasing, rounding).
SLACK_PX = 1.0

# The share of a decade between a label at 1 and one at 2 (log10 2): the closest labels the
# formatter puts between decades.
SPACING = math.log10(2.0)


def _label(artist) -> str:
    """An artist's label; ``_``-prefixed (not in the legend) when it has none."""
    label = artist.get_label()
    return "_none" if label is None else str(label)


def _renderer(fig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def _shrunk(bbox):
    from matplotlib.transforms import Bbox

    return Bbox.from_extents(bbox.x0 + SLACK_PX, bbox.y0 + SLACK_PX, bbox.x1 - SLACK_PX, bbox.y1 - SLACK_PX)


def _overlap(a, b) -> bool:
    a, b = _shrunk(a), _shrunk(b)
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def _texts(fig, renderer) -> list[tuple[str, object, object]]:
    """(description, bbox, artist) of every visible, non-empty text: titles, axis and tick labels, texts."""
    out = []
    for i, ax in enumerate(fig.axes):
        where = f"axes {i} ({ax.get_title(loc='left') or ax.get_title()!r:.40})"
        candidates = [ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label, *ax.texts]
        for axis in (ax.xaxis, ax.yaxis):
            candidates += [label for _, label in _visible_tick_labels(axis, renderer)]
        for t in candidates:
            if not t.get_visible() or not t.get_text().strip():
                continue
            out.append((f"{where}: text {t.get_text()!r:.50}", t.get_window_extent(renderer), t))
    return out


def _visible_tick_labels(axis, renderer):
    """The tick labels matplotlib draws on ``axis`` (inside the view), with their values."""
    lo, hi = sorted(axis.get_view_interval())
    log = axis.get_scale() == "log"
    out = []
    for minor in (False, True):
        ticks = axis.get_minor_ticks() if minor else axis.get_major_ticks()
        locs = axis.get_minorticklocs() if minor else axis.get_majorticklocs()
        for tick, loc in zip(ticks, locs):
            label = tick.label1
            slack = 1e-9 * (abs(loc) if log else max(abs(lo), abs(hi), 1e-300))
            if label.get_visible() and label.get_text().strip() and lo - slack <= loc <= hi + slack:
                out.append((float(loc), label))
    return out


def room_between_decades(axis, renderer) -> bool:
    """Whether ``axis`` has room for labels between its decades: the distance from 1 to 2 in a decade
    exceeds the widest (x) or tallest (y) decade label with a label's gap to spare."""
    lo, hi = sorted(axis.get_view_interval())
    ax = axis.axes
    box = ax.get_window_extent(renderer)
    length = box.width if axis is ax.xaxis else box.height
    decades = math.log10(hi / lo)
    if decades <= 0:
        return False
    labels = [lab for loc, lab in _visible_tick_labels(axis, renderer) if _is_decade(loc)]
    if not labels:
        return True
    extents = [lab.get_window_extent(renderer) for lab in labels]
    size = max(e.width for e in extents) if axis is ax.xaxis else max(e.height for e in extents)
    return SPACING * length / decades >= 1.5 * size + 4


def _is_decade(x: float) -> bool:
    return x > 0 and abs(math.log10(x) - round(math.log10(x))) < 1e-6


def _log_axis_problems(fig, renderer) -> list[str]:
    problems = []
    for i, ax in enumerate(fig.axes):
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            if axis.get_scale() != "log" or not axis.get_visible() or not any(
                    lab.get_visible() for lab in axis.get_ticklabels()):
                continue
            if name == "x" and not any(t.label1.get_visible() and t.label1.get_text() for t in axis.get_major_ticks()):
                continue  # a shared x axis without its own labels (the bottom panel carries them)
            lo, hi = sorted(axis.get_view_interval())
            labelled = [loc for loc, _ in _visible_tick_labels(axis, renderer)]
            first, last = math.ceil(math.log10(lo) - 1e-9), math.floor(math.log10(hi) + 1e-9)
            decades = [10.0 ** k for k in range(first, last + 1)]
            where = f"axes {i} ({ax.get_title(loc='left') or ax.get_title()!r:.40}) {name}"
            missing = [d for d in decades if not any(abs(d - v) <= 1e-9 * d for v in labelled)]
            if missing:
                problems.append(f"{where}: log axis without a label at {', '.join(f'{d:g}' for d in missing)}")
            if room_between_decades(axis, renderer):
                for a, b in zip(decades, decades[1:]):
                    if not any(a * (1 + 1e-9) < v < b * (1 - 1e-9) for v in labelled):
                        problems.append(f"{where}: log axis with room but no label between {a:g} and {b:g}")
                if len(decades) <= 1 and len(labelled) < 2:
                    problems.append(f"{where}: log axis {lo:g}-{hi:g} with room but fewer than two labels")
    return problems


def _bars(ax, renderer) -> list[tuple[str, object]]:
    from matplotlib.container import BarContainer

    out = []
    for c in ax.containers:
        if not isinstance(c, BarContainer):
            continue
        for j, p in enumerate(c.patches):
            if p.get_visible() and p.get_height() != 0 and p.get_width() != 0:
                out.append((f"bar {j} of {c.get_label()!r}", p.get_window_extent(renderer)))
    return out


def _labelled_paths(ax) -> list[tuple[str, object]]:
    """(description, path in display coordinates) of every labelled line and collection of ``ax``."""
    from matplotlib.path import Path

    out = []
    for line in ax.get_lines():
        if _label(line).startswith("_") or not line.get_visible():
            continue
        xy = np.asarray(line.get_xydata(), dtype=float)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if xy.size:
            out.append((f"line {line.get_label()!r:.40}", Path(line.get_transform().transform(xy))))
    for coll in ax.collections:
        if _label(coll).startswith("_") or not coll.get_visible():
            continue
        transform = coll.get_transform()
        for path in coll.get_paths():
            out.append((f"collection {coll.get_label()!r:.40}", path.transformed(transform)))
    return out


def _hits(path, bbox, *, filled: bool) -> bool:
    box = _shrunk(bbox)
    verts = path.vertices
    if len(verts) == 1:
        x, y = verts[0]
        return box.x0 < x < box.x1 and box.y0 < y < box.y1
    if len(verts) > 1 and not filled:
        inside = (verts[:, 0] > box.x0) & (verts[:, 0] < box.x1) & (verts[:, 1] > box.y0) & (verts[:, 1] < box.y1)
        if inside.any():
            return True
    return path.intersects_bbox(box, filled=filled)


def _legend_problems(fig, renderer, texts) -> list[str]:
    problems = []
    legends = [(i, ax, ax.get_legend()) for i, ax in enumerate(fig.axes) if ax.get_legend() is not None]
    legends += [(None, None, lg) for lg in fig.legends]
    figure_box = fig.bbox
    for i, ax, legend in legends:
        box = legend.get_window_extent(renderer)
        where = f"legend of axes {i}" if i is not None else "figure legend"
        if box.x0 < figure_box.x0 - SLACK_PX or box.x1 > figure_box.x1 + SLACK_PX or box.y0 < -SLACK_PX \
                or box.y1 > figure_box.y1 + SLACK_PX:
            problems.append(f"{where}: outside the figure")
        if ax is not None and box.width > ax.get_window_extent(renderer).width + SLACK_PX:
            problems.append(f"{where}: wider ({box.width:.0f} px) than its axes "
                            f"({ax.get_window_extent(renderer).width:.0f} px)")
        for other_ax in fig.axes:
            for name, bar in _bars(other_ax, renderer):
                if _overlap(box, bar):
                    problems.append(f"{where} overlaps {name}")
            for name, path in _labelled_paths(other_ax):
                if _hits(path, box, filled=name.startswith("collection")):
                    problems.append(f"{where} overlaps the data of {name}")
        for name, tbox, _ in texts:
            if _overlap(box, tbox):
                problems.append(f"{where} overlaps {name}")
        for j, _, other in legends:
            if other is not legend and _overlap(box, other.get_window_extent(renderer)) and (j or 0) > (i or 0):
                problems.append(f"{where} overlaps the legend of axes {j}")
    return problems


def _text_problems(fig, renderer, texts) -> list[str]:
    problems = []
    for k, (name, box, artist) in enumerate(texts):
        ax = artist.axes
        for other_name, other_box, _ in texts[k + 1:]:
            if _overlap(box, other_box):
                problems.append(f"{name} overlaps {other_name}")
        if ax is None or artist not in ax.texts:
            continue
        for other_ax in fig.axes:
            for bar_name, bar in _bars(other_ax, renderer):
                if _overlap(box, bar) and not _inside(box, bar):
                    problems.append(f"{name} overlaps {bar_name}")
            for data_name, path in _labelled_paths(other_ax):
                if _hits(path, box, filled=data_name.startswith("collection")):
                    problems.append(f"{name} overlaps the data of {data_name}")
    return problems


def _inside(inner, outer) -> bool:
    return inner.x0 >= outer.x0 and inner.x1 <= outer.x1 and inner.y0 >= outer.y0 and inner.y1 <= outer.y1


def _swatch_problems(fig, renderer) -> list[str]:
    """Legend swatches of patches: the colour of the artist they name, and not a colour composited
    under another translucent patch."""
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Patch

    problems = []
    for i, ax in enumerate(fig.axes):
        patches = [p for p in ax.patches if not _label(p).startswith("_")]
        translucent = [p for p in ax.patches if to_rgba(p.get_facecolor())[3] < 1.0 and p.get_visible()
                       and p.get_fill()]
        for p in patches:
            if p not in translucent:
                continue
            box = p.get_window_extent(renderer)
            for q in translucent:
                if q is not p and _overlap(box, q.get_window_extent(renderer)):
                    problems.append(f"axes {i}: translucent {_label(p)!r:.40} overlaps {_label(q)!r:.40}: "
                                    "the colour drawn there is not its legend swatch")
        legend = ax.get_legend()
        if legend is None:
            continue
        for handle, text in zip(legend.legend_handles, legend.get_texts()):
            if not isinstance(handle, Patch):
                continue
            named = [p for p in ax.patches + list(ax.collections) if _label(p) == text.get_text()]
            for artist in named:
                face = artist.get_facecolor()
                face = face[0] if np.ndim(face) == 2 and len(face) else face
                if not np.allclose(to_rgba(face), to_rgba(handle.get_facecolor()), atol=1e-3):
                    problems.append(f"axes {i}: the legend swatch of {text.get_text()!r:.40} is not the colour drawn")
    return problems


def figure_problems(fig) -> list[str]:
    """Every problem of the module docstring in ``fig``, one line each (empty: none)."""
    renderer = _renderer(fig)
    texts = _texts(fig, renderer)
    return sorted(set(_legend_problems(fig, renderer, texts) + _text_problems(fig, renderer, texts)
                      + _swatch_problems(fig, renderer) + _log_axis_problems(fig, renderer)))
