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

A ``time,force`` CSV table is read too (the sample rate from its uniform time column).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sysid.checks import check_rate
from sysid.errors import InputError
from sysid.io.atomic import write_with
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
        return np.arange(self.force_n.size) / self.sample_rate_hz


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
            h5.create_dataset("force", data=exc.force_n).attrs["unit"] = "N"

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
        force = check_signal(safe_dataset(h5, "force", path, "")[()], f"{path}: force")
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
    if "time" not in names or "force" not in names:
        raise InputError(f"{path}: an excitation table needs columns 'time' and 'force' (has {', '.join(names)})")
    fs = uniform_rate(data["time"], f"{path}: column 'time'")
    return Excitation(force_n=check_signal(data["force"], f"{path}: column 'force'"), sample_rate_hz=fs)

