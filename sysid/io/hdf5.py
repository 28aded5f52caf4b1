"""Reading HDF5 defensively: one check for every dataset teleid reads from a file someone handed it."""

from __future__ import annotations

from pathlib import Path

from sysid.errors import InputError
from sysid.io.recording import (
    MAX_SAMPLES,
)


def safe_dataset(group, name: str, path: Path, where: str, *, max_ndim: int = 1, label: str | None = None):
    """Return ``group[name]`` if it is a plain, hard-linked, in-file numeric dataset.

    Refused, before any data are read: soft, external and user-defined links, virtual datasets and
    external raw storage (each would make us read other objects or files), more than ``max_ndim``
    dimensions, non-numeric types and declared sizes above ``MAX_SAMPLES``. ``label`` replaces
    ``where/name`` in messages (e.g. "variable 'u'" for a MATLAB file).
    """
    import h5py

    what = label or f"{where}/{name}"
    link = group.get(name, getlink=True)
    if link is None:
        raise InputError(f"{path}: missing dataset {what}")
    if not isinstance(link, h5py.HardLink):
        raise InputError(f"{path}: {what} is a {type(link).__name__}; links are refused (they can point at other files)")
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
    if ds.dtype.kind not in "fiu":
        raise InputError(f"{path}: {what}: expected numeric samples, got dtype {ds.dtype}")
    if ds.size > MAX_SAMPLES:
        raise InputError(f"{path}: {what} declares {ds.size} samples, above the limit {MAX_SAMPLES}")
    return ds

