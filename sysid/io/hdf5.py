"""Reading HDF5 defensively: one opener, one group check and one check for every dataset and attribute
teleid reads from a file someone handed it (logs, ETFE files, traces, MATLAB 7.3 files)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from sysid.errors import InputError
from sysid.io.recording import MAX_SAMPLES

__all__ = ["first_line", "float_attr", "hard_group", "open_checked", "safe_dataset", "str_attr"]


@contextmanager
def open_checked(path, *, schema: str, version: int) -> Iterator:
    """Open the HDF5 file ``path`` for reading, check its ``schema`` and ``schema_version`` root
    attributes, and yield it; every failure, inside the block too, is one :class:`InputError`
    naming the file ("no such file", "not a readable HDF5 file", "schema is ...", "damaged or
    unreadable HDF5 content (...)")."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file" if not path.exists() else f"{path}: is not a file")
    try:
        h5 = h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable HDF5 file ({first_line(exc)})") from None
    try:
        with h5:
            found = str_attr(h5.attrs, "schema", path)
            if found != schema:
                raise InputError(f"{path}: schema is {found!r}, expected {schema!r}")
            found_version = float_attr(h5.attrs, "schema_version", path)
            if found_version != version:
                raise InputError(f"{path}: schema_version {found_version:g} is not supported (expected {version})")
            yield h5
    except InputError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise InputError(f"{path}: damaged or unreadable HDF5 content ({first_line(exc)})") from None


def hard_group(parent, name: str, path, *, where: str | None = None):
    """``parent[name]`` if it is a group hard-linked in this file (a link could point elsewhere)."""
    import h5py

    where = where or name
    link = parent.get(name, getlink=True)
    if link is None:
        raise InputError(f"{path}: missing group {where!r}")
    if not isinstance(link, h5py.HardLink) or not isinstance(parent[name], h5py.Group):
        raise InputError(f"{path}: {where!r} is not a group in this file")
    return parent[name]


def safe_dataset(group, name: str, path: Path, where: str, *, max_ndim: int = 1, label: str | None = None,
                 kinds: str = "fiu"):
    """Return ``group[name]`` if it is a plain, hard-linked, in-file numeric dataset.

    Refused, before any data are read: soft, external and user-defined links, virtual datasets and
    external raw storage (each would make us read other objects or files), more than ``max_ndim``
    dimensions, types other than ``kinds`` (numpy kind codes: real numbers by default, "c" for
    complex) and declared sizes above ``MAX_SAMPLES``. ``label`` replaces
    ``where/name`` in messages (e.g. "variable 'u'" for a MATLAB file).
    """
    import h5py

    what = label or f"{where}/{name}"
    link = group.get(name, getlink=True)
    if link is None:
        raise InputError(f"{path}: missing dataset {what}")
    if not isinstance(link, h5py.HardLink):
        raise InputError(f"{path}: {what} is a {type(link).__name__}; links are refused "
                         "(they can point at other files)")
    ds = group[name]
    if not isinstance(ds, h5py.Dataset):
        raise InputError(f"{path}: {what} is not a dataset")
    if ds.is_virtual:
        raise InputError(f"{path}: {what} is a virtual dataset; refused (it reads other files)")
    if ds.external:
        raise InputError(f"{path}: {what} uses external raw storage; refused (it reads other files)")
    if ds.ndim > max_ndim or (max_ndim == 1 and ds.ndim != 1):
        raise InputError(f"{path}: {what}: expected a {max_ndim}-D dataset at most, got shape {ds.shape}"
                         if max_ndim > 1 else f"{path}: {what}: expected a 1-D dataset, got shape {ds.shape}")
    if ds.dtype.kind not in kinds:
        expected = "complex" if kinds == "c" else "numeric"
        raise InputError(f"{path}: {what}: expected {expected} samples, got dtype {ds.dtype}")
    if ds.size > MAX_SAMPLES:
        raise InputError(f"{path}: {what} declares {ds.size} samples, above the limit {MAX_SAMPLES}")
    return ds


def str_attr(attrs, key: str, path, default: str | None = None, *, what: str = "root attribute") -> str:
    """A string attribute (bytes decoded); InputError naming the file if missing or not a string."""
    if key not in attrs:
        if default is not None:
            return default
        raise InputError(f"{path}: missing {what} {key!r}")
    v = attrs[key]
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.size == 1:
        v = v.item()
        if isinstance(v, bytes):
            v = v.decode("utf-8", "replace")
    if not isinstance(v, str):
        raise InputError(f"{path}: {what} {key!r} = {v!r} is not a string")
    return v


def float_attr(attrs, key: str, path, *, default: float | None = None, finite: bool = True,
               what: str = "root attribute") -> float:
    """A numeric attribute, finite unless ``finite=False`` (then +-inf pass, NaN never); ``default``
    when it is missing, else InputError naming the file; a string is not a number."""
    if key not in attrs:
        if default is not None:
            return default
        raise InputError(f"{path}: missing {what} {key!r}")
    raw = attrs[key]
    arr = np.asarray(raw)
    v = None
    if arr.size == 1 and arr.dtype.kind in "biuf":
        v = float(arr.reshape(-1)[0])
    if v is None or math.isnan(v) or (finite and math.isinf(v)):
        shown = arr.reshape(-1)[0].item() if arr.size == 1 and arr.dtype.kind != "O" else raw
        raise InputError(f"{path}: {what} {key!r} = {shown!r} is not a{' finite' if finite else ''} number")
    return v


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (at most 300 characters), for a one-line error."""
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0][:300]
