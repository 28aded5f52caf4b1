"""Reading MATLAB ``.mat`` files (v5 via scipy.io.loadmat, v7.3 via h5py) as a :class:`Recording`.

One file is one trial, read by the rules every foreign log follows (README.md, "File formats"):

* The force and the output are the variables named by ``input_name`` and ``output_name``; a name
  may be a product of variables, ``"vir*gtau"``, for a drive signal times a scalar gain. A name
  not given is found by the conventional-name rule
  (:func:`sysid.io.recording.conventional_names`: ``force``/``input``/``u`` and
  ``position``/``velocity``/``acceleration``/``output``/``y``, any case), else the file is
  refused with its variables listed.
* The sample rate comes from a variable named ``t`` or ``time`` (any case; in seconds, by
  :func:`sysid.io.recording.rate_from_time`), or from ``rate_hz``, which overrides it. A file
  with neither is refused, naming ``--rate``: a MAT file has no place for a rate.
* N axes (:mod:`sysid.io.axis_log`): ``force`` and the output as (samples, N) matrices (an
  (N, samples) matrix is read transposed), or N vectors named ``a,b,c`` by ``input_name`` and
  ``output_name`` (or ``force_x, force_y, ...`` and ``position_x, ...`` found by name).
* Nothing is recognised by a dataset's variable names, lengths or origin, and the reader states
  nothing about how the force behaved between samples (``attrs`` has no ``"intersample"``): that
  is decided from the data or by ``teleid fit --intersample``.

v7.3 files get the same refusals as teleid logs (no soft, external or user-defined links, no
external storage, no virtual datasets), since they would make us read other files; declared sizes
are checked before any array is read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sysid.checks import OUTPUT_KINDS, check_output_kind, check_rate
from sysid.errors import InputError
from sysid.io.axis_log import MAX_AXES, AxisColumns, axis_columns, check_axis_pair, default_axis_names
from sysid.io.hdf5 import first_line, safe_dataset
from sysid.io.recording import (
    MAX_SAMPLES,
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

__all__ = ["read_mat"]


def read_mat(path, *, input_name: str | None = None, output_name: str | None = None,
             output_kind: str | None = None, rate_hz: float | None = None) -> Recording:
    """Read one MATLAB file as a one-trial :class:`Recording` (rules in the module docstring).

    Parameters
    ----------
    path : path
    input_name, output_name : str, optional
        The force and output variables, or products of variables (``"vir*gtau"``).
    output_kind : {"position", "velocity", "acceleration"}, optional
        What the output measures (default: the output's name if it is one of these, else
        position).
    rate_hz : float, optional
        Sample rate [Hz]; overrides a time variable.

    Returns
    -------
    Recording
        ``attrs`` holds the ``input_name`` and ``output_name`` used; ``warnings`` the names taken
        by convention and the time base's findings.

    Raises
    ------
    InputError
        An unreadable file; no sample rate; no force or output by name or by convention;
        missing, non-numeric or non-vector variables; unequal lengths; non-finite samples.
    """
    path = Path(path)
    if output_kind is not None:
        check_output_kind(output_kind)
    if rate_hz is not None:
        rate_hz = check_rate(rate_hz, "rate_hz")
    v73 = _is_hdf5(path)
    names = _names_v73(path) if v73 else _names_v5(path)
    t_name = time_name(names, str(path), what="variable")
    if t_name is None and rate_hz is None:
        raise _no_rate(path)
    axes = axis_columns(names, str(path), input_name=input_name, output_name=output_name, output_kind=output_kind)
    if axes is not None:
        return _read_axes(path, names, axes, t_name, rate_hz)
    input_name, output_name, warnings = conventional_names(names, str(path), input_name=input_name,
                                                           output_name=output_name, what="variable")
    wanted = _names_in(input_name) | _names_in(output_name) | ({t_name} if t_name else set())
    data = _load_v73(path, wanted) if v73 else _load_v5(path, wanted)
    force = _variable(data, input_name, path, names, matrix=True)
    out = _variable(data, output_name, path, names, matrix=True)
    if force.ndim == 0 or out.ndim == 0:
        raise InputError(f"{path}: {input_name!r} and {output_name!r} must be vectors, not scalars")
    kind = output_kind or (output_name.lower() if output_name.lower() in OUTPUT_KINDS else "position")
    if force.ndim == 2 or out.ndim == 2:  # N axes as (samples, N) matrices
        n = force.shape[-1] if force.ndim == 2 else out.shape[-1]
        axes = AxisColumns((input_name,) * n, (output_name,) * n, default_axis_names(n), kind)
        return _axes_recording(path, axes, check_axis_pair(force, out, str(path), output_name),
                               _rate(data, t_name, force.shape[0], rate_hz, path, names), warnings)
    force, out = check_pair(force, out, str(path), output_name)
    time_base = _rate(data, t_name, force.size, rate_hz, path, names)
    return Recording(
        trials=(Trial(name=path.stem, force=force, output=out, source=str(path)),),
        sample_rate_hz=time_base.fs_hz,
        output_kind=kind,
        sources=(str(path),),
        attrs={"input_name": input_name, "output_name": output_name},
        warnings=(*warnings, *time_base.warnings),
        rate_tolerance=time_base.rate_tolerance,
    )


def _read_axes(path: Path, names: list[str], axes: AxisColumns, t_name: str | None,
               rate_hz: float | None) -> Recording:
    """An N-axis trial from one vector per axis and kind (:func:`sysid.io.axis_log.axis_columns`)."""
    wanted = {n for expr in (*axes.inputs, *axes.outputs) for n in _names_in(expr)} | ({t_name} if t_name else set())
    data = _load_v73(path, wanted) if _is_hdf5(path) else _load_v5(path, wanted)
    columns = [[_variable(data, e, path, names) for e in exprs] for exprs in (axes.inputs, axes.outputs)]
    if any(c.ndim == 0 for group in columns for c in group):
        raise InputError(f"{path}: the axes' variables must be vectors, not scalars")
    if len({c.size for group in columns for c in group}) != 1:
        raise InputError(f"{path}: the axes' variables {', '.join((*axes.inputs, *axes.outputs))} differ in length")
    pair = check_axis_pair(np.column_stack(columns[0]), np.column_stack(columns[1]), str(path), axes.output_kind)
    return _axes_recording(path, axes, pair, _rate(data, t_name, pair[0].shape[0], rate_hz, path, names), ())


def _axes_recording(path: Path, axes: AxisColumns, pair, time_base: TimeBase, warnings) -> Recording:
    return Recording(
        trials=(Trial(name=path.stem, force=pair[0], output=pair[1], source=str(path)),),
        sample_rate_hz=time_base.fs_hz,
        output_kind=axes.output_kind,
        sources=(str(path),),
        attrs={"input_name": ",".join(axes.inputs), "output_name": ",".join(axes.outputs)},
        warnings=(*warnings, *time_base.warnings),
        rate_tolerance=time_base.rate_tolerance,
        axis_names=axes.names,
    )


def _rate(data: dict, t_name: str | None, n: int, rate_hz: float | None, path: Path,
          names: list[str]) -> TimeBase:
    if t_name is None:
        if rate_hz is None:
            raise _no_rate(path)
        return TimeBase(rate_hz, RATE_TOLERANCE)
    t = _variable(data, t_name, path, names)
    where = f"{path}: variable {t_name!r}"
    if t.ndim == 0 or t.size != n:
        raise InputError(f"{where} has {t.size} samples, the force {n}")
    if rate_hz is not None:
        return TimeBase(rate_hz, RATE_TOLERANCE, overridden_rate(t, rate_hz, where))
    return rate_from_time(t, where, row=lambda i: f"sample {i}")


def _no_rate(path: Path) -> InputError:
    return InputError(f"{path}: no time variable ('t' or 'time') and no --rate: give the sample rate with --rate")


def _is_hdf5(path: Path) -> bool:
    import h5py

    try:
        return bool(h5py.is_hdf5(path))
    except OSError:
        return False


def _unreadable(path: Path, exc: BaseException) -> InputError:
    return InputError(f"{path}: not a readable MATLAB file ({first_line(exc)[:200]})")


def _names_v5(path: Path) -> list[str]:
    """The variables of a v5 file in file order, their declared sizes checked from the headers."""
    import scipy.io

    try:
        found = scipy.io.whosmat(path)
    except Exception as exc:  # noqa: BLE001 - scipy raises MatReadError, ValueError, struct.error, zlib.error...
        raise _unreadable(path, exc) from None
    for name, shape, _cls in found:
        size = int(np.prod(shape, dtype=np.int64)) if len(shape) else 1
        if size > MAX_SAMPLES:
            raise InputError(f"{path}: variable {name!r} declares {size} elements, above the limit {MAX_SAMPLES}")
    return [name for name, _shape, _cls in found]


def _load_v5(path: Path, names: set[str]) -> dict:
    import scipy.io

    try:
        raw = scipy.io.loadmat(path, squeeze_me=False, struct_as_record=True, variable_names=sorted(names))
    except Exception as exc:  # noqa: BLE001 - any parser failure on a damaged file is bad input
        raise _unreadable(path, exc) from None
    return {k: v for k, v in raw.items() if not k.startswith("__")}


def _names_v73(path: Path) -> list[str]:
    """The top-level variables of a v7.3 file (HDF5 lists them sorted by name)."""
    import h5py

    try:
        with h5py.File(path, "r") as h5:
            return [k for k in h5.keys() if not k.startswith("#")]  # '#refs#' and '#subsystem#' are MATLAB's
    except Exception as exc:  # noqa: BLE001 - h5py raises many types on damaged files
        raise InputError(f"{path}: damaged or unreadable MATLAB 7.3 file ({first_line(exc)[:200]})") from None


def _load_v73(path: Path, names: set[str]) -> dict:
    import h5py

    out = {}
    try:
        with h5py.File(path, "r") as h5:
            for name in names:
                if h5.get(name, getlink=True) is None:
                    continue
                ds = safe_dataset(h5, name, path, "", max_ndim=2, label=f"variable {name!r}")
                out[name] = ds[()]
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - h5py raises many types on damaged files
        raise InputError(f"{path}: damaged or unreadable MATLAB 7.3 file ({first_line(exc)[:200]})") from None
    return out


def _variable(data: dict, expr: str, path: Path, names: list[str], *, matrix: bool = False) -> np.ndarray:
    """A variable, or the product of variables ``a*b*...`` (scalars broadcast); with ``matrix``, an
    N-axis (samples, N) matrix too (an (N, samples) one transposed)."""
    value = None
    for name in (p.strip() for p in expr.split("*")):
        if name not in data:
            have = ", ".join(repr(n) for n in names) or "none"
            raise InputError(f"{path}: missing variable {name!r} (file has {have})")
        arr = np.asarray(data[name])
        if arr.dtype.kind not in "fiu":
            raise InputError(f"{path}: variable {name!r} has dtype {arr.dtype}, not numeric")
        if matrix and arr.ndim == 2 and 2 <= min(arr.shape) <= MAX_AXES:
            arr = arr.astype(float) if arr.shape[0] >= arr.shape[1] else arr.astype(float).T
        elif arr.size != 1 and min(arr.shape) != 1:
            raise InputError(f"{path}: variable {name!r} has shape {arr.shape}; expected a vector"
                             + (f" or a (samples, N) matrix of 2 to {MAX_AXES} axes" if matrix else ""))
        else:
            arr = arr.astype(float).reshape(-1) if arr.size != 1 else arr.astype(float).reshape(())
        if value is not None and value.ndim and arr.ndim and value.size != arr.size:
            raise InputError(f"{path}: cannot multiply in {expr!r}: {name!r} has {arr.size} samples, "
                             f"the rest {value.size}")
        value = arr if value is None else value * arr
    return np.asarray(value)


def _names_in(expr: str) -> set[str]:
    return {p.strip() for p in expr.split("*")}
