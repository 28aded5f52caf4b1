"""Reading and writing measurement logs: the one owner of the teleid log format.

Formats (see README.md, "File formats")
---------------------------------------
HDF5 (``.h5``/``.hdf5``), several trials per file:
    root attributes ``schema = "teleid-log"``, ``schema_version = 1``, ``sample_rate_hz``,
    ``position_unit`` ("m" or "rad"), ``force_unit`` ("N" or "N m"), ``output_kind`` (optional,
    default "position") and provenance (``tool_version``, ``command``, ``testbed``, ``seed``,
    ``created``); groups ``trials/<name>/`` with 1-D float datasets ``force`` (motor force command
    Ff) and ``position`` (motor encoder reading xm) of equal length. Trials are read in name order.
CSV (``.csv``), one trial per file: a header row naming ``time`` [s], ``force`` and one of
    ``position``, ``velocity``, ``acceleration`` (the output kind follows the column name). The
    sample rate comes from the time column, which must be uniform.
MATLAB (``.mat``, v5 and v7.3): see :mod:`sysid.io.matlab`.

Reading is defensive: a file someone hands us may be truncated, hostile or simply wrong. HDF5 soft,
external and user-defined links, external raw storage and virtual datasets are refused (they would
make us read other files); declared sizes are checked before any array is allocated; every sample
must be finite. Each problem raises :class:`InputError` naming the file and the field.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sysid.checks import OUTPUT_KINDS, check_choice, check_output_kind, check_rate
from sysid.errors import InputError, ParameterError
from sysid.io.atomic import write_with
from sysid.io.hdf5 import first_line, float_attr, safe_dataset, str_attr
from sysid.io.recording import (
    FORCE_UNITS,
    MIN_SAMPLES,
    POSITION_UNITS,
    RATE_TOLERANCE,
    Recording,
    Trial,
    check_pair,
    uniform_rate,
)

__all__ = ["LOG_SCHEMA", "LOG_SCHEMA_VERSION", "read_log", "write_csv_trial", "write_log"]

LOG_SCHEMA = "teleid-log"


LOG_SCHEMA_VERSION = 1


def read_log(
    paths,
    *,
    input_name: str | None = None,
    output_name: str | None = None,
    output_kind: str | None = None,
    rate_hz: float | None = None,
) -> Recording:
    """Read trials from HDF5 logs, CSV tables and MATLAB files into one :class:`Recording`.

    Parameters
    ----------
    paths : path or sequence of paths
    input_name, output_name : str, optional
        Column or variable names of the force and the output in foreign files (CSV, MATLAB).
    output_kind : {"position", "velocity", "acceleration"}, optional
        What the output measures when its name does not say so.
    rate_hz : float, optional
        Sample rate for files that carry none (a CSV without a time column, a MATLAB file).

    Raises
    ------
    InputError
        For any unreadable or invalid file, naming the file and the problem.
    ParameterError
        A bad ``output_kind`` or ``rate_hz``.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from sysid.io.logs import read_log, write_log
    >>> path = Path(tempfile.mkdtemp()) / "log.h5"
    >>> force = np.sin(np.arange(5000) / 50.0)
    >>> write_log(path, {"trial-001": (force, 1e-3 * force)}, sample_rate_hz=5000.0)
    >>> rec = read_log(path)
    >>> rec.n_trials, rec.sample_rate_hz, rec.position_unit, len(rec.trials[0])
    (1, 5000.0, 'm', 5000)
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError("no input files given")
    if output_kind is not None:
        check_output_kind(output_kind)
    if rate_hz is not None:
        rate_hz = check_rate(rate_hz, "rate_hz")
    parts = []
    for path in paths:
        suffix = path.suffix.lower()
        if not path.exists():
            raise InputError(f"{path}: no such file")
        if path.is_dir():
            raise InputError(f"{path}: is a directory, not a log file")
        if suffix in (".h5", ".hdf5"):
            parts.append(_read_hdf5(path))
        elif suffix == ".csv":
            parts.append(_read_csv(path, input_name, output_name, output_kind, rate_hz))
        elif suffix == ".mat":
            from sysid.io.matlab import read_mat

            parts.append(read_mat(path, input_name, output_name, output_kind, rate_hz))
        else:
            raise InputError(f"{path}: unknown log format {suffix!r} (expected .h5, .csv or .mat)")
    return _combine(parts)


def _combine(parts: list[Recording]) -> Recording:
    first = parts[0]
    trials: list[Trial] = []
    for rec in parts:
        src = rec.sources[0] if rec.sources else "?"
        if abs(rec.sample_rate_hz - first.sample_rate_hz) > RATE_TOLERANCE * first.sample_rate_hz:
            raise InputError(
                f"{src}: sample rate {rec.sample_rate_hz:g} Hz differs from "
                f"{first.sample_rate_hz:g} Hz in {first.sources[0]}; trials must share one rate"
            )
        for key in ("output_kind", "position_unit", "force_unit"):
            if getattr(rec, key) != getattr(first, key):
                raise InputError(
                    f"{src}: {key} {getattr(rec, key)!r} differs from {getattr(first, key)!r} "
                    f"in {first.sources[0]}"
                )
        trials.extend(rec.trials)
    return Recording(
        trials=tuple(trials),
        sample_rate_hz=first.sample_rate_hz,
        position_unit=first.position_unit,
        force_unit=first.force_unit,
        output_kind=first.output_kind,
        sources=tuple(s for rec in parts for s in rec.sources),
        attrs=dict(first.attrs),
    )


def _read_hdf5(path: Path) -> Recording:
    import h5py

    try:
        h5 = h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable HDF5 file ({first_line(exc)})") from None
    try:
        with h5:
            attrs = h5.attrs
            schema = str_attr(attrs, "schema", path)
            if schema != LOG_SCHEMA:
                raise InputError(f"{path}: schema is {schema!r}, expected {LOG_SCHEMA!r}")
            version = float_attr(attrs, "schema_version", path)
            if version != LOG_SCHEMA_VERSION:
                raise InputError(f"{path}: schema_version {version:g} is not supported (expected {LOG_SCHEMA_VERSION})")
            fs = check_rate(float_attr(attrs, "sample_rate_hz", path), f"{path}: sample_rate_hz", error=InputError)
            pos_unit = check_choice(str_attr(attrs, "position_unit", path), POSITION_UNITS, f"{path}: position_unit",
                                    error=InputError)
            force_unit = check_choice(str_attr(attrs, "force_unit", path), FORCE_UNITS, f"{path}: force_unit",
                                      error=InputError)
            kind = str_attr(attrs, "output_kind", path, default="position")
            check_output_kind(kind, f"{path}: output_kind", error=InputError)
            link = h5.get("trials", getlink=True)
            if link is None:
                raise InputError(f"{path}: missing group 'trials'")
            if not isinstance(link, h5py.HardLink) or not isinstance(h5["trials"], h5py.Group):
                raise InputError(f"{path}: 'trials' is not a group in this file")
            group = h5["trials"]
            names = sorted(group.keys())
            if not names:
                raise InputError(f"{path}: group 'trials' holds no trials")
            trials = []
            for name in names:
                tl = group.get(name, getlink=True)
                if not isinstance(tl, h5py.HardLink) or not isinstance(group[name], h5py.Group):
                    raise InputError(f"{path}: trials/{name} is not a group in this file")
                g = group[name]
                where = f"trials/{name}"
                f_ds = safe_dataset(g, "force", path, where)
                x_ds = safe_dataset(g, kind, path, where) if kind in g else safe_dataset(g, "position", path, where)
                if f_ds.shape != x_ds.shape:
                    raise InputError(f"{path}: {where}: force has {f_ds.size} samples but {x_ds.name.split('/')[-1]} has {x_ds.size}")
                force, out = check_pair(f_ds[()], x_ds[()], f"{path}: {where}", x_ds.name.split("/")[-1])
                trials.append(Trial(name=str(name), force=force, output=out, source=str(path)))
            provenance = {}
            for k in ("tool_version", "command", "testbed", "seed", "created"):
                if k in attrs:
                    v = attrs[k]
                    provenance[k] = v.decode() if isinstance(v, bytes) else (v.item() if hasattr(v, "item") else v)
    except InputError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise InputError(f"{path}: damaged or unreadable HDF5 content ({first_line(exc)})") from None
    return Recording(
        trials=tuple(trials),
        sample_rate_hz=fs,
        position_unit=pos_unit,
        force_unit=force_unit,
        output_kind=kind,
        sources=(str(path),),
        attrs=provenance,
    )


_UNIT_SUFFIX = re.compile(r"\s*[\[(].*[\])]\s*$")


def _column_key(name: str) -> str:
    return _UNIT_SUFFIX.sub("", name.strip().strip('"').strip("'")).strip().lower()


def _read_csv(path: Path, input_name, output_name, output_kind, rate_hz) -> Recording:
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            header_line = fh.readline()
            body = fh.read()
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({first_line(exc)})") from None
    if not header_line.strip():
        raise InputError(f"{path}: empty file (a header row naming time, force and position is needed)")
    names = [_column_key(c) for c in header_line.rstrip("\r\n").split(",")]
    if len(set(names)) != len(names):
        raise InputError(f"{path}: repeated column names in header {names}")
    want_in = _column_key(input_name) if input_name else "force"
    if want_in not in names:
        raise InputError(f"{path}: missing column {want_in!r} (header has {', '.join(names)})")
    if output_name:
        want_out = _column_key(output_name)
        if want_out not in names:
            raise InputError(f"{path}: missing column {want_out!r} (header has {', '.join(names)})")
        kind = output_kind or (want_out if want_out in OUTPUT_KINDS else "position")
    else:
        present = [k for k in OUTPUT_KINDS if k in names]
        if not present:
            raise InputError(
                f"{path}: missing column 'position' (or 'velocity' / 'acceleration'); header has {', '.join(names)}"
            )
        if len(present) > 1:
            raise InputError(f"{path}: several output columns {present}; name one with --output")
        want_out = present[0]
        kind = output_kind or want_out
    n_cols = len(names)
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("error")
            data = np.loadtxt(body.splitlines(), delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError as exc:
        msg = first_line(exc)
        m = re.search(r"at row (\d+), column (\d+)", msg)
        if m:
            row, col = int(m.group(1)) + 2, int(m.group(2))
            cname = names[col - 1] if 0 < col <= n_cols else "?"
            raise InputError(f"{path}: non-numeric value in column {cname!r} at line {row}") from None
        raise InputError(f"{path}: malformed CSV ({msg})") from None
    except UserWarning:
        data = np.empty((0, n_cols))
    if data.size == 0:
        raise InputError(f"{path}: no data rows below the header (at least {MIN_SAMPLES} needed)")
    if data.shape[1] != n_cols:
        raise InputError(f"{path}: rows have {data.shape[1]} values but the header names {n_cols} columns")
    columns = {name: data[:, i] for i, name in enumerate(names)}
    if "time" in columns:
        fs = uniform_rate(columns["time"], f"{path}: column 'time'")
        if rate_hz is not None and abs(fs - rate_hz) > 1e-3 * rate_hz:
            raise InputError(f"{path}: time column gives {fs:g} Hz but --rate is {rate_hz:g} Hz")
    elif rate_hz is not None:
        fs = float(rate_hz)
    else:
        raise InputError(f"{path}: missing column 'time' (or give the sample rate with --rate)")
    force, out = check_pair(columns[want_in], columns[want_out], str(path), want_out)
    return Recording(
        trials=(Trial(name=path.stem, force=force, output=out, source=str(path)),),
        sample_rate_hz=fs,
        output_kind=kind,
        sources=(str(path),),
    )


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
    """
    import h5py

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


def write_csv_trial(path, time_s, force_n, output, *, output_kind: str = "position", force: bool = False) -> None:
    """Write one trial as a ``time,force,<output_kind>`` CSV table, atomically (round-trip precision)."""
    from sysid.io.atomic import write_text_atomic

    data = np.column_stack([time_s, force_n, output])
    lines = [f"time,force,{output_kind}"]
    lines.extend(",".join(repr(float(v)) for v in row) for row in data)
    write_text_atomic(path, "\n".join(lines) + "\n", force=force)

