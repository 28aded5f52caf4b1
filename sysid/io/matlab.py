"""Reading MATLAB ``.mat`` files (v5 via scipy.io.loadmat, v7.3 via h5py) as a :class:`Recording`.

One file is one trial. Variables are named with ``input_name`` (the force) and ``output_name``; a
name may be a product of variables, ``"vir*gtau"``, for a drive signal times a scalar gain. Without
names, two published layouts are recognised and otherwise ``force`` and ``position`` (or the
``output_kind``) are looked for:

* Silverbox benchmark (Wigren & Schoukens 2013): input ``V1``, output ``V2`` (both in V), sample
  rate 1e7 / 2**14 Hz (the files carry none). Both are sampled by one ADC from band-limited
  signals, so the recording is marked ``attrs["intersample"] = "bl"`` (the fit then compares the
  continuous response, not the ZOH one; at 610 Hz the two differ by 21 deg at 72 Hz).
* EMPS benchmark (Janot et al. 2019): force ``vir*gtau`` [N], position ``qm`` [m], time ``t`` [s].

The sample rate comes from a time variable (``t`` or ``time``, which must be uniform), else from
``rate_hz``, else from the recognised layout. v7.3 files get the same refusals as teleid logs (no
soft, external or user-defined links, no external storage, no virtual datasets), since they would
make us read other files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sysid.checks import OUTPUT_KINDS, check_output_kind, check_rate
from sysid.errors import InputError
from sysid.io.hdf5 import safe_dataset
from sysid.io.recording import (
    MAX_SAMPLES,
    Recording,
    Trial,
    check_pair,
    uniform_rate,
)

__all__ = ["SILVERBOX_RATE_HZ", "read_mat"]

SILVERBOX_RATE_HZ = 1e7 / 2**14


_TIME_NAMES = ("t", "time")


def _is_hdf5(path: Path) -> bool:
    import h5py

    try:
        return bool(h5py.is_hdf5(path))
    except OSError:
        return False


def _load_v5(path: Path) -> dict:
    import scipy.io

    try:
        # Declared sizes first (whosmat reads the headers only): refuse huge arrays before loadmat
        # would allocate them.
        for name, shape, _cls in scipy.io.whosmat(path):
            size = int(np.prod(shape, dtype=np.int64)) if len(shape) else 1
            if size > MAX_SAMPLES:
                raise InputError(f"{path}: variable {name!r} declares {size} elements, above the limit {MAX_SAMPLES}")
        raw = scipy.io.loadmat(path, squeeze_me=False, struct_as_record=True)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any parser failure on a damaged file is bad input
        # (scipy raises MatReadError, ValueError, struct.error, zlib.error, ... on damaged files)
        text = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        raise InputError(f"{path}: not a readable MATLAB file ({text})") from None
    return {k: v for k, v in raw.items() if not k.startswith("__")}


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
        text = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        raise InputError(f"{path}: damaged or unreadable MATLAB 7.3 file ({text})") from None
    return out


def _variable(data: dict, expr: str, path: Path) -> np.ndarray:
    """A variable, or the product of variables ``a*b*...`` (scalars broadcast)."""
    value = None
    for name in (p.strip() for p in expr.split("*")):
        if name not in data:
            have = ", ".join(sorted(data)) or "none"
            raise InputError(f"{path}: missing variable {name!r} (file has {have})")
        arr = np.asarray(data[name])
        if arr.dtype.kind not in "fiu":
            raise InputError(f"{path}: variable {name!r} has dtype {arr.dtype}, not numeric")
        if arr.size != 1 and min(arr.shape) != 1:
            raise InputError(f"{path}: variable {name!r} has shape {arr.shape}; expected a vector")
        arr = arr.astype(float).reshape(-1) if arr.size != 1 else arr.astype(float).reshape(())
        if value is not None and value.ndim and arr.ndim and value.size != arr.size:
            raise InputError(f"{path}: cannot multiply in {expr!r}: {name!r} has {arr.size} samples, "
                             f"the rest {value.size}")
        value = arr if value is None else value * arr
    return np.asarray(value)


def _names_in(expr: str | None) -> set[str]:
    return {p.strip() for p in expr.split("*")} if expr else set()


def read_mat(path, input_name=None, output_name=None, output_kind=None, rate_hz=None) -> Recording:
    """Read one MATLAB file as a one-trial :class:`Recording` (module docstring).

    Raises
    ------
    InputError
        Missing or non-vector variables, unequal lengths, non-finite samples, no sample rate.
    """
    path = Path(path)
    if output_kind is not None:
        check_output_kind(output_kind)
    if rate_hz is not None:
        rate_hz = check_rate(rate_hz, "rate_hz")
    known = {"V1", "V2", "vir", "gtau", "qm", "force", "position", "velocity", "acceleration", *_TIME_NAMES}
    wanted = known | _names_in(input_name) | _names_in(output_name)
    data = _load_v73(path, wanted) if _is_hdf5(path) else _load_v5(path)
    layout_rate = None
    intersample = "zoh"
    if input_name is None and output_name is None and {"V1", "V2"} <= data.keys():
        input_name, output_name, layout_rate = "V1", "V2", SILVERBOX_RATE_HZ
        intersample = "bl"  # both voltages sampled by the same ADC from band-limited signals
    elif input_name is None and output_name is None and {"vir", "gtau", "qm"} <= data.keys():
        input_name, output_name = "vir*gtau", "qm"
    kind = output_kind or (output_name if output_name in OUTPUT_KINDS else "position")
    if input_name is None:
        input_name = "force"
    if output_name is None:
        present = [k for k in OUTPUT_KINDS if k in data]
        if len(present) != 1:
            raise InputError(
                f"{path}: name the force and output variables with --input/--output "
                f"(file has {', '.join(sorted(data)) or 'no variables'})"
            )
        output_name = present[0]
        kind = output_kind or output_name
    force = _variable(data, input_name, path)
    out = _variable(data, output_name, path)
    if force.ndim == 0 or out.ndim == 0:
        raise InputError(f"{path}: {input_name!r} and {output_name!r} must be vectors, not scalars")
    force, out = check_pair(force, out, str(path), output_name)
    time_name = next((n for n in _TIME_NAMES if n in data), None)
    if time_name is not None:
        t = _variable(data, time_name, path)
        if t.ndim == 0 or t.size != force.size:
            raise InputError(f"{path}: time variable {time_name!r} has {t.size} samples, force {force.size}")
        fs = uniform_rate(t, f"{path}: variable {time_name!r}")
        if rate_hz is not None and abs(fs - rate_hz) > 1e-3 * rate_hz:
            raise InputError(f"{path}: time variable gives {fs:g} Hz but --rate is {rate_hz:g} Hz")
    elif rate_hz is not None:
        fs = float(rate_hz)
    elif layout_rate is not None:
        fs = layout_rate
    else:
        raise InputError(f"{path}: no time variable ('t' or 'time'); give the sample rate with --rate")
    return Recording(
        trials=(Trial(name=path.stem, force=force, output=out, source=str(path)),),
        sample_rate_hz=float(fs),
        output_kind=kind,
        sources=(str(path),),
        attrs={"input_name": input_name, "output_name": output_name, "intersample": intersample},
    )

