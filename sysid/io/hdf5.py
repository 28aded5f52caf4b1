"""Reading HDF5 defensively: one check for every dataset teleid reads from a file someone handed it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sysid.errors import InputError
from sysid.io.recording import MAX_SAMPLES

__all__ = ["first_line", "float_attr", "safe_dataset", "str_attr"]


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


def str_attr(attrs, key: str, path, default: str | None = None) -> str:
    """A string root attribute (bytes decoded); InputError naming the file if missing or not a string."""
    if key not in attrs:
        if default is not None:
            return default
        raise InputError(f"{path}: missing root attribute {key!r}")
    v = attrs[key]
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.size == 1:
        v = v.item()
        if isinstance(v, bytes):
            v = v.decode("utf-8", "replace")
    if not isinstance(v, str):
        raise InputError(f"{path}: root attribute {key!r} = {v!r} is not a string")
    return v


def float_attr(attrs, key: str, path) -> float:
    """A finite numeric root attribute; InputError naming the file if missing or not a finite number."""
    if key not in attrs:
        raise InputError(f"{path}: missing root attribute {key!r}")
    v = attrs[key]
    try:
        v = float(np.asarray(v).reshape(-1)[0]) if np.asarray(v).size == 1 else None
    except (TypeError, ValueError):
        v = None
    if v is None or not np.isfinite(v):
        raise InputError(f"{path}: root attribute {key!r} = {attrs[key]!r} is not a finite number")
    return v


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (at most 300 characters), for a one-line error."""
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0][:300]
