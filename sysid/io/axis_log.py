"""N-axis logs: the force and the output of every axis, one column per axis, in each log format.

A master with N axes is identified from trials whose force and output are (samples, N) arrays:
column j is the force command of axis j and the output of axis j, all sampled together (sample k
of every output taken before force k acts, as for one axis). A 1-D array is one axis, so every
one-axis log reads as before. :mod:`sysid.io.logs` reads and writes them; this module holds what
is particular to N axes.

HDF5 (``teleid-log``, schema version 1, as for one axis)
    datasets ``trials/<name>/force`` and ``trials/<name>/<output_kind>`` of shape (samples, N);
    root attributes ``n_axes`` (N), ``axis_names`` (N strings) and ``position_unit``,
    ``force_unit``, each one string (every axis) or N strings (one per axis: a rotary axis beside
    linear ones).
CSV
    columns ``force_<axis>`` and ``position_<axis>`` (or ``velocity_<axis>``,
    ``acceleration_<axis>``), the axes named by the suffixes in the order of the force columns
    (``force_x, force_y, force_z``); or the columns ``--input-column a,b,c`` and
    ``--output-column d,e,f`` name, axis by axis. Each column may state its unit in its header
    (``force_x [N]``), as for one axis.
MATLAB
    variables ``force`` and ``position`` (or another output name) as (samples, N) matrices, or N
    vectors named by ``--input-column a,b,c`` and ``--output-column d,e,f``.

Axes without names are called x, y, z (up to three), else 1 .. N.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sysid.checks import OUTPUT_KINDS
from sysid.errors import InputError, ParameterError
from sysid.io.recording import MIN_SAMPLES

__all__ = [
    "MAX_AXES",
    "AxisColumns",
    "LogAxes",
    "axis_columns",
    "check_axis_pair",
    "check_axis_signal",
    "default_axis_names",
    "joined_unit",
    "read_hdf5_axes",
    "split_names",
]

MAX_AXES = 16  # a master has three to seven; more columns than this is a misread file


@dataclass(frozen=True)
class LogAxes:
    """The axes of an N-axis log: their names and each one's position and force unit."""

    names: tuple[str, ...]
    position_units: tuple[str, ...]
    force_units: tuple[str, ...]

    @property
    def n_axes(self) -> int:
        return len(self.names)

    @classmethod
    def of(cls, n_axes: int, position_unit: str | Sequence[str] = "m", force_unit: str | Sequence[str] = "N",
           names: Sequence[str] | None = None) -> LogAxes:
        """``n_axes`` axes, one unit for all or one per axis, named ``names`` (default x, y, z or 1..N)."""
        if isinstance(n_axes, bool) or not isinstance(n_axes, int) or not 2 <= n_axes <= MAX_AXES:
            raise ParameterError(f"n_axes = {n_axes!r} must be a whole number from 2 to {MAX_AXES}")
        axes = cls(tuple(default_axis_names(n_axes) if names is None else (str(n) for n in names)),
                   _per_axis(position_unit, n_axes, "position_unit"), _per_axis(force_unit, n_axes, "force_unit"))
        if len(axes.names) != n_axes or len(set(axes.names)) != n_axes or not all(axes.names):
            raise ParameterError(f"axis names {list(axes.names)} must be {n_axes} distinct, non-empty names")
        return axes


def _per_axis(unit, n: int, what: str) -> tuple[str, ...]:
    units = (unit,) * n if isinstance(unit, str) else tuple(str(u) for u in unit)
    if len(units) != n:
        raise ParameterError(f"{what} names {len(units)} units for {n} axes")
    return units


def default_axis_names(n_axes: int) -> tuple[str, ...]:
    """x, y, z for up to three axes, else "1" .. "N"."""
    return ("x", "y", "z")[:n_axes] if n_axes <= 3 else tuple(str(i + 1) for i in range(n_axes))


def joined_unit(units: Sequence[str]) -> str:
    """The unit all axes share, else the axes' units joined by commas (``"m,m,rad"``)."""
    return units[0] if len(set(units)) == 1 else ",".join(units)


def split_names(name: str | None) -> list[str] | None:
    """``"a,b,c"`` -> ``["a", "b", "c"]`` (an N-axis column list); None for one name or none."""
    if name is None or "," not in name:
        return None
    parts = [p.strip() for p in name.split(",")]
    if not all(parts):
        raise InputError(f"column list {name!r} has an empty name")
    return parts


def check_axis_signal(values, where: str) -> np.ndarray:
    """Validate one N-axis signal: a (samples, N) numeric, finite array, 2 <= N <= MAX_AXES, enough
    samples. Returns it as float64."""
    arr = np.asarray(values)
    if arr.ndim != 2 or not 2 <= arr.shape[1] <= MAX_AXES:
        raise InputError(f"{where}: expected a (samples, N) array with 2 to {MAX_AXES} axes, got shape {arr.shape}")
    if arr.dtype.kind not in "fiu":
        raise InputError(f"{where}: expected numeric samples, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if arr.shape[0] < MIN_SAMPLES:
        raise InputError(f"{where}: {arr.shape[0]} samples is too few (at least {MIN_SAMPLES} needed)")
    bad = ~np.isfinite(arr)
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        raise InputError(f"{where}: sample {i} of axis {j + 1} is {arr[i, j]} "
                         "(NaN or infinite samples are not allowed)")
    return arr


def check_axis_pair(force, output, where: str, out_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate an N-axis trial: two signals (:func:`check_axis_signal`) of one shape."""
    arrays = [check_axis_signal(force, f"{where}/force"), check_axis_signal(output, f"{where}/{out_name}")]
    if arrays[0].shape != arrays[1].shape:
        raise InputError(f"{where}: force has shape {arrays[0].shape} but {out_name} has {arrays[1].shape}")
    return arrays[0], arrays[1]


def read_hdf5_axes(attrs, path, n_axes_found: int) -> LogAxes | None:
    """The axes an HDF5 log declares with its root attribute ``n_axes`` (None without it: one axis,
    whose datasets must be 1-D); ``n_axes_found`` is the first trial's force's column count."""
    if "n_axes" not in attrs:
        return None
    raw = attrs["n_axes"]
    n = int(raw) if np.asarray(raw).dtype.kind in "iu" and np.asarray(raw).size == 1 else None
    if n is None or n != n_axes_found:
        raise InputError(f"{path}: root attribute n_axes = {raw!r} does not match the force's {n_axes_found} "
                         "column(s)")
    try:
        return LogAxes.of(n, _strings(attrs, "position_unit", path), _strings(attrs, "force_unit", path),
                          _strings(attrs, "axis_names", path) if "axis_names" in attrs else None)
    except ParameterError as exc:
        raise InputError(f"{path}: {exc}") from None


def _strings(attrs, key: str, path) -> str | list[str]:
    if key not in attrs:
        raise InputError(f"{path}: missing root attribute {key!r}")
    v = attrs[key]
    values = [v] if isinstance(v, (str, bytes)) else list(np.asarray(v).reshape(-1))
    out = [x.decode("utf-8", "replace") if isinstance(x, bytes) else x for x in values]
    if not all(isinstance(x, str) for x in out):
        raise InputError(f"{path}: root attribute {key!r} = {v!r} is not a string or a list of strings")
    return out[0] if isinstance(v, (str, bytes)) else out


@dataclass(frozen=True)
class AxisColumns:
    """The columns (or MATLAB variables) of an N-axis log, axis by axis."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    names: tuple[str, ...]
    output_kind: str


_AXIS_COLUMN = re.compile(r"^(force|position|velocity|acceleration)_(.+)$")


def axis_columns(keys: Sequence[str], where: str, *, input_name: str | None, output_name: str | None,
                 output_kind: str | None) -> AxisColumns | None:
    """The axes' force and output columns of a CSV or MATLAB file; None when it is a one-axis file.

    N-axis when ``input_name`` or ``output_name`` is a comma list (the axes in its order), or when
    neither is given and the file has two or more ``force_<axis>`` columns and none named like the
    one-axis force (module docstring). The output kind is ``output_kind``, else the output columns'
    prefix (``velocity_x``), else position.
    """
    inputs, outputs = split_names(input_name), split_names(output_name)
    if inputs is None and outputs is None:
        if input_name is not None or output_name is not None:
            return None
        inputs = [k for k in keys if (m := _AXIS_COLUMN.match(k)) and m.group(1) == "force"]
        if len(inputs) < 2 or any(k in ("force", "input", "u") for k in keys):
            return None
        suffixes = [k.split("_", 1)[1] for k in inputs]
        kinds = [kind for kind in OUTPUT_KINDS if all(f"{kind}_{s}" in keys for s in suffixes)]
        if len(kinds) != 1:
            raise InputError(f"{where}: force columns {', '.join(inputs)} need one output column per axis, "
                             f"position_<axis>, velocity_<axis> or acceleration_<axis> (found {len(kinds)} sets); "
                             "name them with --output-column a,b,c")
        outputs = [f"{kinds[0]}_{s}" for s in suffixes]
    if inputs is None or outputs is None or len(inputs) != len(outputs):
        raise InputError(f"{where}: an N-axis log needs as many output columns as force columns: "
                         f"--input-column {input_name!r}, --output-column {output_name!r}")
    if not 2 <= len(inputs) <= MAX_AXES:
        raise InputError(f"{where}: {len(inputs)} axes; an N-axis log has 2 to {MAX_AXES}")
    prefixes = {m.group(1) if m else "" for m in (_AXIS_COLUMN.match(k.lower()) for k in outputs)}
    kind = output_kind or (prefixes.pop() if len(prefixes) == 1 and prefixes <= set(OUTPUT_KINDS) else "position")
    suffixes = [m.group(2) if (m := _AXIS_COLUMN.match(k.lower())) else "" for k in inputs]
    names = suffixes if all(suffixes) and len(set(suffixes)) == len(suffixes) else default_axis_names(len(inputs))
    return AxisColumns(tuple(inputs), tuple(outputs), tuple(names), kind)
