"""Reading and writing measurement logs: the one owner of the teleid log format.

Formats (see README.md, "File formats")
---------------------------------------
HDF5 (``.h5``/``.hdf5``), several trials per file:
    root attributes ``schema = "teleid-log"``, ``schema_version = 1``, ``sample_rate_hz``,
    ``position_unit`` ("m" or "rad"), ``force_unit`` ("N" or "N m"), ``output_kind`` (optional,
    default "position") and provenance (``tool_version``, ``command``, ``testbed``, ``seed``,
    ``created``); groups ``trials/<name>/`` with 1-D float datasets ``force`` (motor force command
    Ff) and ``position`` (motor encoder reading xm) of equal length. Trials are read in name order.
CSV (``.csv``), one trial per file:
    a header row naming the columns, then one row per sample; comments, delimiters and units in
    the header as :mod:`sysid.io.csv_table` reads them. The force, output and time columns are
    found by :func:`sysid.io.recording.conventional_names` unless named. The time's unit (s, ms,
    us, ns) converts it to seconds; the force's and the output's give the log's units, which
    ``force_unit``/``position_unit`` must not contradict. The sample rate comes from the time
    column (:func:`sysid.io.recording.rate_from_time`: steps off the median by up to 5 % are
    jitter, accepted with a warning; dropped samples and time in ms or µs are refused with the
    fix), or from ``rate_hz``, which overrides the time column. Files whose rates agree within what
    their time bases fix are read at one rate (:func:`_common_rate`).
MATLAB (``.mat``, v5 and v7.3): see :mod:`sysid.io.matlab`.
N axes, every format: force and output as (samples, N) arrays, one column per axis (HDF5 root
    attributes ``n_axes``, ``axis_names``, per-axis units; CSV columns ``force_x, force_y, ...``);
    :mod:`sysid.io.axis_log`. A 1-D array is one axis.

Every trial's force then passes :func:`sysid.io.saturation.check_drive` (a saturated drive is
refused). Reading is defensive: a file someone hands us may be truncated, hostile or simply wrong.
HDF5 soft, external and user-defined links, external raw storage and virtual datasets are refused
(they would make us read other files); declared sizes are checked before any array is allocated;
every sample must be finite. Each problem raises :class:`InputError` naming the file and the field;
what is sound but worth knowing is in :attr:`Recording.warnings`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sysid.checks import OUTPUT_KINDS, check_choice, check_output_kind, check_positive, check_rate
from sysid.errors import InputError, ParameterError
from sysid.io.atomic import write_with
from sysid.io.axis_log import (
    LogAxes,
    axis_columns,
    check_axis_pair,
    default_axis_names,
    joined_unit,
    read_hdf5_axes,
)
from sysid.io.csv_table import TIME_UNITS, Table, column_key, declared_units, read_table
from sysid.io.hdf5 import float_attr, hard_group, open_checked, safe_dataset, str_attr
from sysid.io.recording import (
    FORCE_UNITS,
    FOREIGN_FORCE_UNITS,
    FOREIGN_POSITION_UNITS,
    POSITION_UNITS,
    RATE_TOLERANCE,
    Recording,
    TimeBase,
    Trial,
    check_pair,
    conventional_names,
    overridden_rate,
    rate_from_time,
    time_name,
)
from sysid.io.saturation import check_drive

__all__ = ["LOG_SCHEMA", "LOG_SCHEMA_VERSION", "read_log", "write_axis_log", "write_csv_trial", "write_log"]

LOG_SCHEMA = "teleid-log"


LOG_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class _ReadOptions:
    """What ``read_log`` was told about the files, checked once."""

    input_name: str | None
    output_name: str | None
    output_kind: str | None
    rate_hz: float | None
    position_unit: str | None
    force_unit: str | None
    force_limit: float | None


def read_log(
    paths,
    *,
    input_name: str | None = None,
    output_name: str | None = None,
    output_kind: str | None = None,
    rate_hz: float | None = None,
    position_unit: str | None = None,
    force_unit: str | None = None,
    force_limit: float | None = None,
) -> Recording:
    """Read trials from HDF5 logs, CSV tables and MATLAB files into one :class:`Recording`.

    Parameters
    ----------
    paths : path or sequence of paths
    input_name, output_name : str, optional
        Column or variable names of the force and the output in foreign files (CSV, MATLAB; a
        MATLAB name may be a product ``"vir*gtau"``). Without them, the conventional names
        (:func:`sysid.io.recording.conventional_names`) are looked for.
    output_kind : {"position", "velocity", "acceleration"}, optional
        What the output measures when its name does not say so.
    rate_hz : float, optional
        Sample rate [Hz] of foreign files; it overrides a time column (with a warning when they
        differ by more than 1 %). Required where a file has no time column.
    position_unit : {"m", "rad", "V"}, optional
        Unit of the output of foreign files (default m). A unit the file declares (HDF5
        attributes, a CSV header) must agree.
    force_unit : {"N", "N m", "V", "A"}, optional
        Unit of the force of foreign files (default N), likewise.
    force_limit : float, optional
        The largest |force| the drive delivers, in the log's force unit: a larger sample or a
        flat top at it is refused (:func:`sysid.io.saturation.check_drive`).

    Returns
    -------
    Recording
        The trials of all files in order, with ``warnings`` from every file.

    Raises
    ------
    InputError
        For any unreadable or invalid file, naming the file and the problem.
    ParameterError
        For an option out of range.

    Examples
    --------
    A foreign CSV: semicolons, a comment, unit-suffixed headers and conventional names.

    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from sysid.io.logs import read_log
    >>> path = Path(tempfile.mkdtemp()) / "rig.csv"
    >>> rows = [f"{k / 1000!r};{np.sin(k / 7):.6f};{np.cos(k / 7):.6f}" for k in range(500)]
    >>> _ = path.write_text("# rig 3, 2026-12-14\\ntime (s);u [N];y [m]\\n" + "\\n".join(rows))
    >>> rec = read_log(path)
    >>> print(f"{rec.sample_rate_hz:.6g} Hz, {rec.n_trials} trial, {rec.output_kind} in {rec.position_unit}")
    1000 Hz, 1 trial, position in m
    >>> print(rec.warnings[0].removeprefix(f"{path}: "))
    took 'u' as the force and 'y' as the output by name; --input-column/--output-column choose others
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError("no input files given")
    options = _ReadOptions(
        input_name=input_name,
        output_name=output_name,
        output_kind=None if output_kind is None else check_output_kind(output_kind),
        rate_hz=None if rate_hz is None else check_rate(rate_hz, "rate_hz"),
        position_unit=None if position_unit is None else check_choice(position_unit, FOREIGN_POSITION_UNITS,
                                                                      "position_unit"),
        force_unit=None if force_unit is None else check_choice(force_unit, FOREIGN_FORCE_UNITS, "force_unit"),
        force_limit=None if force_limit is None else check_positive(force_limit, "force_limit"),
    )
    return _combine([_checked_drive(_read_one(path, options), options.force_limit) for path in paths])


def _read_one(path: Path, options: _ReadOptions) -> Recording:
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, not a log file")
    suffix = path.suffix.lower()
    declared: dict[str, str] | list[dict[str, str]]
    if suffix in (".h5", ".hdf5"):
        rec = _read_hdf5(path)
        declared = ({"position": rec.position_unit, "force": rec.force_unit} if not rec.axis_units else
                    [{"position": x, "force": f} for x, f in rec.axis_units])
    elif suffix == ".csv":
        rec, declared = _read_csv(path, options)
    elif suffix == ".mat":
        from sysid.io.matlab import read_mat

        rec = read_mat(path, input_name=options.input_name, output_name=options.output_name,
                       output_kind=options.output_kind, rate_hz=options.rate_hz)
        declared = {}
    else:
        raise InputError(f"{path}: unknown log format {suffix!r} (expected .h5, .csv or .mat)")
    return _with_units(rec, path, declared, options)


def _with_units(rec: Recording, path: Path, declared: dict[str, str] | list[dict[str, str]],
                options: _ReadOptions) -> Recording:
    """The units the file declares, else the options', else m and N; a contradiction is refused
    (a log in rad fitted as metres would give a wrong model silently). An N-axis file declares a
    dict per axis."""
    per_axis = []
    for axis in (declared if isinstance(declared, list) else [declared]):
        units = []
        for name, given, default in (("position", options.position_unit, "m"), ("force", options.force_unit, "N")):
            have = axis.get(name)
            if given is not None and have is not None and given != have:
                raise InputError(f"{path}: the log declares {name}_unit {have!r}, --{name}-unit says {given!r}")
            units.append(have or given or default)
        per_axis.append((units[0], units[1]))
    if not isinstance(declared, list):
        return replace(rec, position_unit=per_axis[0][0], force_unit=per_axis[0][1])
    return replace(rec, position_unit=joined_unit([u[0] for u in per_axis]),
                   force_unit=joined_unit([u[1] for u in per_axis]), axis_units=tuple(per_axis))


def _checked_drive(rec: Recording, force_limit: float | None) -> Recording:
    found = [w for t in rec.trials for j, f in enumerate(t.force.reshape(len(t), -1).T)
             for w in check_drive(f, f"{t.source}: trial {t.name}" + (f", axis {rec.axis_names[j]}"
                                                                       if t.n_axes > 1 else ""),
                                  force_limit=force_limit)]
    return replace(rec, warnings=(*rec.warnings, *found)) if found else rec


def _combine(parts: list[Recording]) -> Recording:
    """One recording of every file's trials, at their common rate (:func:`_common_rate`), in their
    common units and output kind."""
    first = parts[0]
    for rec in parts[1:]:
        for key in ("output_kind", "position_unit", "force_unit", "n_axes", "axis_names", "axis_units"):
            if getattr(rec, key) != getattr(first, key):
                raise InputError(
                    f"{_source(rec)}: {key} {getattr(rec, key)!r} differs from {getattr(first, key)!r} "
                    f"in {_source(first)}"
                )
    fs_hz, tolerance, note = _common_rate(parts)
    return Recording(
        trials=tuple(t for rec in parts for t in rec.trials),
        sample_rate_hz=fs_hz,
        position_unit=first.position_unit,
        force_unit=first.force_unit,
        output_kind=first.output_kind,
        sources=tuple(s for rec in parts for s in rec.sources),
        attrs=dict(first.attrs),
        warnings=(*(w for rec in parts for w in rec.warnings), *note),
        rate_tolerance=tolerance,
        axis_names=first.axis_names,
        axis_units=first.axis_units,
    )


def _source(rec: Recording) -> str:
    return rec.sources[0] if rec.sources else "?"


def _common_rate(parts: list[Recording]) -> tuple[float, float, tuple[str, ...]]:
    """(rate [Hz], its relative tolerance, a note) of trials that share one rate.

    Two recordings share a rate when their rates differ by at most the sum of their tolerances
    (:attr:`Recording.rate_tolerance`: a time column's clock jitter, else :data:`RATE_TOLERANCE`);
    any two that do not are refused, both named. Measured rates that differ are combined as the
    total number of steps over the total time, sum(n_i - 1) / sum((n_i - 1) / fs_i), with a note.
    """
    for i, rec in enumerate(parts):
        for other in parts[:i]:
            gap = abs(rec.sample_rate_hz - other.sample_rate_hz)
            allowed = (rec.rate_tolerance + other.rate_tolerance) * max(rec.sample_rate_hz, other.sample_rate_hz)
            if gap > allowed:
                raise InputError(
                    f"{_source(rec)}: sample rate {rec.sample_rate_hz:.9g} Hz differs from "
                    f"{other.sample_rate_hz:.9g} Hz in {_source(other)} by more than their time bases' "
                    f"uncertainty ({allowed:.3g} Hz); trials must share one rate"
                )
    rates = [rec.sample_rate_hz for rec in parts]
    if max(rates) == min(rates):
        return rates[0], min(rec.rate_tolerance for rec in parts), ()
    steps = [len(t) - 1 for rec in parts for t in rec.trials]
    durations = [(len(t) - 1) / rec.sample_rate_hz for rec in parts for t in rec.trials]
    fs_hz = sum(steps) / sum(durations)
    note = (f"{', '.join(s for rec in parts for s in rec.sources)}: the time columns give {min(rates):.9g} to "
            f"{max(rates):.9g} Hz, one rate within their clock jitter; the trials are read at {fs_hz:.9g} Hz",)
    return fs_hz, max(rec.rate_tolerance for rec in parts), note


def _read_hdf5(path: Path) -> Recording:
    with open_checked(path, schema=LOG_SCHEMA, version=LOG_SCHEMA_VERSION) as h5:
        attrs = h5.attrs
        fs = check_rate(float_attr(attrs, "sample_rate_hz", path), f"{path}: sample_rate_hz", error=InputError)
        kind = str_attr(attrs, "output_kind", path, default="position")
        check_output_kind(kind, f"{path}: output_kind", error=InputError)
        group = hard_group(h5, "trials", path)
        names = sorted(group.keys())
        if not names:
            raise InputError(f"{path}: group 'trials' holds no trials")
        first = safe_dataset(hard_group(group, names[0], path, where=f"trials/{names[0]}"), "force", path,
                             f"trials/{names[0]}", max_ndim=2)
        axes = read_hdf5_axes(attrs, path, 1 if first.ndim == 1 else int(first.shape[1]))
        if axes is None:
            pos_units, force_units = [str_attr(attrs, "position_unit", path)], [str_attr(attrs, "force_unit", path)]
        else:
            pos_units, force_units = list(axes.position_units), list(axes.force_units)
        pos_units = [check_choice(u, POSITION_UNITS, f"{path}: position_unit", error=InputError) for u in pos_units]
        force_units = [check_choice(u, FORCE_UNITS, f"{path}: force_unit", error=InputError) for u in force_units]
        trials = []
        for name in names:
            where = f"trials/{name}"
            g = hard_group(group, name, path, where=where)
            ndim = 1 if axes is None else 2
            f_ds = safe_dataset(g, "force", path, where, max_ndim=ndim)
            x_ds = safe_dataset(g, kind if kind in g else "position", path, where, max_ndim=ndim)
            out_name = x_ds.name.split("/")[-1]
            if f_ds.shape != x_ds.shape:
                raise InputError(f"{path}: {where}: force has {f_ds.size} samples but {out_name} has {x_ds.size}"
                                 if axes is None else
                                 f"{path}: {where}: force has shape {f_ds.shape} but {out_name} has {x_ds.shape}")
            check = check_pair if axes is None else check_axis_pair
            force, out = check(f_ds[()], x_ds[()], f"{path}: {where}", out_name)
            trials.append(Trial(name=str(name), force=force, output=out, source=str(path)))
        provenance = {}
        for k in ("tool_version", "command", "testbed", "seed", "created"):
            if k in attrs:
                v = attrs[k]
                provenance[k] = v.decode() if isinstance(v, bytes) else (v.item() if hasattr(v, "item") else v)
    return Recording(
        trials=tuple(trials),
        sample_rate_hz=fs,
        position_unit=joined_unit(pos_units),
        force_unit=joined_unit(force_units),
        output_kind=kind,
        sources=(str(path),),
        attrs=provenance,
        axis_names=() if axes is None else axes.names,
        axis_units=() if axes is None else tuple(zip(pos_units, force_units, strict=True)),
    )


# ------------------------------------------------------------------------------------------- CSV


def _read_csv(path: Path, options: _ReadOptions) -> tuple[Recording, dict[str, str] | list[dict[str, str]]]:
    """One trial from a CSV table (:mod:`sysid.io.csv_table`), with the units its header declares."""
    table = read_table(path)
    time_base = _csv_rate(path, table, time_name(table.keys, str(path)), options.rate_hz)
    axes = axis_columns(table.keys, str(path), output_kind=options.output_kind,
                        input_name=None if options.input_name is None else column_key(options.input_name),
                        output_name=None if options.output_name is None else column_key(options.output_name))
    if axes is not None:
        return _read_csv_axes(path, table, axes, time_base)
    in_key, out_key, warnings = conventional_names(
        table.keys, str(path),
        input_name=column_key(options.input_name) if options.input_name else None,
        output_name=column_key(options.output_name) if options.output_name else None)
    for key in (in_key, out_key):
        if key not in table.keys:
            raise InputError(f"{path}: missing column {key!r} (header has {', '.join(table.keys)})")
    kind = options.output_kind or (out_key if out_key in OUTPUT_KINDS else "position")
    force, out = check_pair(table.column(in_key), table.column(out_key), str(path), out_key)
    rec = Recording(
        trials=(Trial(name=path.stem, force=force, output=out, source=str(path)),),
        sample_rate_hz=time_base.fs_hz,
        output_kind=kind,
        sources=(str(path),),
        warnings=(*warnings, *time_base.warnings),
        rate_tolerance=time_base.rate_tolerance,
    )
    return rec, declared_units(table, in_key, out_key, kind, str(path))


def _read_csv_axes(path: Path, table: Table, axes, time_base: TimeBase) -> tuple[Recording, list[dict[str, str]]]:
    """One N-axis trial from a CSV table: a force and an output column per axis (:mod:`sysid.io.axis_log`)."""
    for key in (*axes.inputs, *axes.outputs):
        if key not in table.keys:
            raise InputError(f"{path}: missing column {key!r} (header has {', '.join(table.keys)})")
    force, out = check_axis_pair(np.column_stack([table.column(k) for k in axes.inputs]),
                                 np.column_stack([table.column(k) for k in axes.outputs]), str(path), axes.output_kind)
    rec = Recording(
        trials=(Trial(name=path.stem, force=force, output=out, source=str(path)),),
        sample_rate_hz=time_base.fs_hz,
        output_kind=axes.output_kind,
        sources=(str(path),),
        warnings=time_base.warnings,
        rate_tolerance=time_base.rate_tolerance,
        axis_names=axes.names,
    )
    return rec, [declared_units(table, i, o, axes.output_kind, str(path))
                 for i, o in zip(axes.inputs, axes.outputs, strict=True)]


def _csv_rate(path: Path, table: Table, time_key: str | None, rate_hz: float | None) -> TimeBase:
    if time_key is None:
        if rate_hz is None:
            raise InputError(f"{path}: no time column ('time' or 't') and no --rate: give the sample rate with --rate")
        return TimeBase(rate_hz, RATE_TOLERANCE)
    unit = table.unit(time_key)
    if unit is not None and unit not in TIME_UNITS:
        raise InputError(f"{path}: column {time_key!r} is in {unit!r}; time units teleid reads: s, ms, us, ns")
    t = table.column(time_key) * TIME_UNITS[unit or "s"]
    where = f"{path}: column {time_key!r}"
    if rate_hz is None:
        return rate_from_time(t, where, row=lambda i: f"line {table.lines[i]}")
    return TimeBase(rate_hz, RATE_TOLERANCE, overridden_rate(t, rate_hz, where))


def write_log(
    path,
    trials: dict[str, tuple[np.ndarray, np.ndarray]],
    *,
    sample_rate_hz: float,
    position_unit: str = "m",
    force_unit: str = "N",
    output_kind: str = "position",
    attrs: dict | None = None,
    force: bool = False,
) -> None:
    """Write trials ``{name: (force, output)}`` as a teleid HDF5 log, atomically.

    ``attrs`` (provenance) are stored as root attributes; they may not override the schema keys.
    Force and output (samples, N) arrays make an N-axis log (:func:`write_axis_log`, the axes named
    x, y, z or 1 .. N); ``position_unit`` and ``force_unit`` may then be one unit per axis.
    """
    import h5py

    first = next(iter(trials.values()), None)
    if first is not None and np.ndim(first[0]) == 2:
        axes = LogAxes.of(int(np.shape(first[0])[1]), position_unit, force_unit)
        write_axis_log(path, trials, axes, sample_rate_hz=sample_rate_hz, output_kind=output_kind, attrs=attrs,
                       force=force)
        return
    check_output_kind(output_kind)
    check_rate(sample_rate_hz, "sample_rate_hz")
    check_choice(position_unit, POSITION_UNITS, "position_unit")
    check_choice(force_unit, FORCE_UNITS, "force_unit")
    checked = {}
    for name, (f, x) in trials.items():
        if not name or "/" in name or name in (".", ".."):
            raise ParameterError(f"trial name {name!r} is not a valid HDF5 group name")
        checked[name] = check_pair(f, x, f"trial {name}", output_kind)

    def writer(tmp: Path) -> None:
        with h5py.File(tmp, "w") as h5:
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v
            h5.attrs["schema"] = LOG_SCHEMA
            h5.attrs["schema_version"] = LOG_SCHEMA_VERSION
            h5.attrs["sample_rate_hz"] = float(sample_rate_hz)
            h5.attrs["position_unit"] = position_unit
            h5.attrs["force_unit"] = force_unit
            h5.attrs["output_kind"] = output_kind
            g = h5.create_group("trials")
            for name, (f, x) in checked.items():
                t = g.create_group(name)
                t.create_dataset("force", data=f).attrs["unit"] = force_unit
                unit = {"position": position_unit, "velocity": position_unit + "/s",
                        "acceleration": position_unit + "/s^2"}[output_kind]
                t.create_dataset(output_kind, data=x).attrs["unit"] = unit

    write_with(path, writer, force=force)


def write_axis_log(path, trials: dict[str, tuple[np.ndarray, np.ndarray]], axes: LogAxes, *, sample_rate_hz: float,
                   output_kind: str = "position", attrs: dict | None = None, force: bool = False) -> None:
    """Write N-axis trials ``{name: (force, output)}``, each a (samples, N) array, as a teleid HDF5 log.

    The format is :func:`write_log`'s with the root attributes ``n_axes``, ``axis_names`` and the
    units of ``axes`` (one string when every axis shares it, else one per axis;
    :mod:`sysid.io.axis_log`); the datasets are gzip-compressed (a log played one axis at a time is
    mostly zero force, an encoder's counts repeat: about a quarter of the size).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from sysid.io.axis_log import LogAxes
    >>> from sysid.io.logs import read_log, write_axis_log
    >>> path = Path(tempfile.mkdtemp()) / "three-axis.h5"
    >>> f = np.random.default_rng(1).standard_normal((500, 3))
    >>> write_axis_log(path, {"t1": (f, 1e-3 * f)}, LogAxes.of(3, ["m", "m", "rad"], ["N", "N", "N m"]),
    ...                sample_rate_hz=5000.0)
    >>> rec = read_log(path)
    >>> rec.n_axes, rec.axis_names, rec.position_unit, rec.trials[0].force.shape
    (3, ('x', 'y', 'z'), 'm,m,rad', (500, 3))
    """
    import h5py

    check_output_kind(output_kind)
    check_rate(sample_rate_hz, "sample_rate_hz")
    for u in axes.position_units:
        check_choice(u, POSITION_UNITS, "position_unit")
    for u in axes.force_units:
        check_choice(u, FORCE_UNITS, "force_unit")
    checked = {}
    for name, (f, x) in trials.items():
        if not name or "/" in name or name in (".", ".."):
            raise ParameterError(f"trial name {name!r} is not a valid HDF5 group name")
        checked[name] = check_axis_pair(f, x, f"trial {name}", output_kind)
        if checked[name][0].shape[1] != axes.n_axes:
            raise ParameterError(f"trial {name} has {checked[name][0].shape[1]} axes, the log {axes.n_axes}")
    per_s = {"position": "", "velocity": "/s", "acceleration": "/s^2"}[output_kind]

    def unit_attr(units: tuple[str, ...]):
        return units[0] if len(set(units)) == 1 else list(units)

    def writer(tmp: Path) -> None:
        with h5py.File(tmp, "w") as h5:
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v
            h5.attrs["schema"] = LOG_SCHEMA
            h5.attrs["schema_version"] = LOG_SCHEMA_VERSION
            h5.attrs["sample_rate_hz"] = float(sample_rate_hz)
            h5.attrs["position_unit"] = unit_attr(axes.position_units)
            h5.attrs["force_unit"] = unit_attr(axes.force_units)
            h5.attrs["output_kind"] = output_kind
            h5.attrs["n_axes"] = axes.n_axes
            h5.attrs["axis_names"] = list(axes.names)
            g = h5.create_group("trials")
            packed = {"compression": "gzip", "compression_opts": 4, "shuffle": True}  # N axes of zeros and counts
            for name, (f, x) in checked.items():
                t = g.create_group(name)
                t.create_dataset("force", data=f, **packed).attrs["unit"] = unit_attr(axes.force_units)
                t.create_dataset(output_kind, data=x, **packed).attrs["unit"] = unit_attr(
                    tuple(u + per_s for u in axes.position_units))

    write_with(path, writer, force=force)


def write_csv_trial(path, time_s, force_n, output, *, output_kind: str = "position", force: bool = False) -> None:
    """Write one trial as a ``time,force,<output_kind>`` CSV table, atomically (round-trip precision).

    (samples, N) force and output make an N-axis table ``time,force_x,...,<output_kind>_x,...``
    (the axes named x, y, z or 1 .. N).
    """
    from sysid.io.atomic import write_text_atomic

    data = np.column_stack([time_s, force_n, output])
    lines = [f"time,force,{output_kind}"]
    if np.ndim(force_n) == 2:
        names = default_axis_names(int(np.shape(force_n)[1]))
        lines = [",".join(["time", *(f"force_{a}" for a in names), *(f"{output_kind}_{a}" for a in names)])]
    lines.extend(",".join(repr(float(v)) for v in row) for row in data)
    write_text_atomic(path, "\n".join(lines) + "\n", force=force)

