"""The excitation file (``teleid excite`` writes it, ``teleid record`` plays it) and its reader.

File format (``teleid-excitation``, schema version 1): HDF5 with dataset ``force`` [N] and root
attributes ``schema``, ``schema_version``, ``sample_rate_hz``, every parameter of the design that made
it, the values derived from the design, and provenance. ``shape`` says which design:

* ``"log"`` or ``"linear"`` (swept sine): ``f_start_hz``, ``f_stop_hz``, ``duration_s``,
  ``amplitude_n``, ``fade_s``, ``tail_s``;
* ``"binary"`` (random binary): ``f_lo_hz``, ``f_hi_hz``, ``duration_s``, ``amplitude_n``,
  ``hold_samples``, ``seed``, ``tail_s``;
* ``"multisine"``: ``f_lo_hz``, ``f_hi_hz``, ``duration_s``, ``amplitude_n`` (the peak),
  ``periods``, ``phases`` (``"random"`` or ``"schroeder"``), ``seed``, and derived
  ``period_samples``, ``first_bin``, ``last_bin`` (every DFT bin of a period between them is
  excited), ``bin_spacing_hz``.

An excitation for N axes (``teleid excite --axes N``) holds ``force`` as a (samples, N) array,
column j the force of axis j, with the root attributes ``n_axes``, ``axis_layout``
(``"segments"``: the design played on one axis at a time; ``"hadamard"``: on every axis at once
with Hadamard signs, one sign pattern per segment), ``segment_samples`` and ``hadamard_order``
(:func:`sysid.multiaxis.excitation.for_axes`).

A ``time,force`` CSV table is read too (the sample rate from its uniform time column), and for N
axes a ``time,force_x,force_y,...`` table.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sysid.checks import check_rate
from sysid.errors import InputError
from sysid.io.atomic import write_with
from sysid.io.axis_log import check_axis_signal
from sysid.io.hdf5 import float_attr, open_checked, safe_dataset
from sysid.io.recording import check_signal

__all__ = ["EXCITATION_SCHEMA", "EXCITATION_SCHEMA_VERSION", "Excitation", "read_excitation", "write_excitation"]

EXCITATION_SCHEMA = "teleid-excitation"
EXCITATION_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Excitation:
    force_n: np.ndarray
    sample_rate_hz: float
    design: Any = None  # the design dataclass that made it; its fields become attributes
    attrs: dict | None = None  # values derived from the design (written), or every root attribute (read)

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.force_n.shape[0]) / self.sample_rate_hz

    @property
    def n_axes(self) -> int:
        """1 for a 1-D force, N for a (samples, N) one."""
        return 1 if self.force_n.ndim == 1 else int(self.force_n.shape[1])


def write_excitation(path, exc: Excitation, *, attrs: dict | None = None, force: bool = False) -> None:
    """Write the excitation HDF5 file atomically."""
    import h5py

    def writer(tmp: Path) -> None:
        with h5py.File(tmp, "w") as h5:
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v
            h5.attrs["schema"] = EXCITATION_SCHEMA
            h5.attrs["schema_version"] = EXCITATION_SCHEMA_VERSION
            h5.attrs["sample_rate_hz"] = float(exc.sample_rate_hz)
            if exc.design is not None:
                for k, v in asdict(exc.design).items():
                    if k != "sample_rate_hz":
                        h5.attrs[k] = v
                for k, v in (exc.attrs or {}).items():
                    h5.attrs[k] = v
            # N axes: gzip-compressed (a sweep played one axis at a time is mostly zeros)
            packed = {"compression": "gzip", "compression_opts": 4, "shuffle": True} if exc.force_n.ndim == 2 else {}
            h5.create_dataset("force", data=exc.force_n, **packed).attrs["unit"] = "N"

    write_with(path, writer, force=force)


def read_excitation(path) -> Excitation:
    """Read an excitation: a teleid-excitation HDF5 file or a ``time,force`` CSV table."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.suffix.lower() == ".csv":
        return _read_excitation_csv(path)
    with open_checked(path, schema=EXCITATION_SCHEMA, version=EXCITATION_SCHEMA_VERSION) as h5:
        fs = check_rate(float_attr(h5.attrs, "sample_rate_hz", path), f"{path}: sample_rate_hz", error=InputError)
        multi = "n_axes" in h5.attrs
        raw = safe_dataset(h5, "force", path, "", max_ndim=2 if multi else 1)[()]
        force = check_axis_signal(raw, f"{path}: force") if multi else check_signal(raw, f"{path}: force")
        if multi and force.shape[1] != float_attr(h5.attrs, "n_axes", path):
            raise InputError(f"{path}: force has {force.shape[1]} columns, the root attribute n_axes says "
                             f"{h5.attrs['n_axes']}")
        if not np.any(force):
            raise InputError(f"{path}: force is zero everywhere; there is nothing to play")
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h5.attrs.items()}
    return Excitation(force_n=force, sample_rate_hz=fs, attrs=attrs)


def _read_excitation_csv(path: Path) -> Excitation:
    from sysid.io.recording import uniform_rate

    try:
        data = np.genfromtxt(path, delimiter=",", names=True, dtype=float, invalid_raise=True)
    except (ValueError, OSError) as exc:
        raise InputError(f"{path}: malformed CSV ({str(exc).splitlines()[0][:200]})") from None
    names = data.dtype.names or ()
    axes = [n for n in names if n.startswith("force_")]
    if "time" not in names or ("force" not in names and len(axes) < 2):
        raise InputError(f"{path}: an excitation table needs columns 'time' and 'force', or 'force_x', "
                         f"'force_y', ... (has {', '.join(names)})")
    fs = uniform_rate(data["time"], f"{path}: column 'time'")
    if "force" in names:
        return Excitation(force_n=check_signal(data["force"], f"{path}: column 'force'"), sample_rate_hz=fs)
    force = check_axis_signal(np.column_stack([data[n] for n in axes]), f"{path}: columns {', '.join(axes)}")
    return Excitation(force_n=force, sample_rate_hz=fs, attrs={"n_axes": len(axes)})

