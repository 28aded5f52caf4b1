"""The ETFE as an HDF5 file (``teleid fit --etfe-out``): its schema, writer and validating reader.

Schema ``teleid-etfe``, version 1. Root attributes ``schema``, ``schema_version``,
``sample_rate_hz`` and how the estimate was made (``estimator``, ``smooth_bins``, ``log_smooth``,
``leakage``, ``n_trials``, ``n_periods``, ``period_samples``, ``output_kind``, ``record_samples``,
``intersample``: the fields of :class:`~sysid.frequency_response.FrequencyResponse`) plus provenance;
1-D datasets over the kept bins, each with a ``unit``: ``f_hz`` [Hz], ``response`` and
``raw_response`` (complex) [m/N], ``magnitude`` [m/N], ``phase`` [rad], ``uncertainty`` [m/N],
``coherence`` [1] and ``input_power`` [N^2], in the log's units where they are others (root
attributes ``position_unit`` and ``force_unit``; the response is position per force, ``V/A`` say,
the input power force squared). Every attribute and dataset is required (the two units default to
m and N).

N axes (:func:`write_matrix_etfe`): the same schema with the root attribute ``n_axes`` (N > 1),
``axis_names``, ``estimator = "h1"``, ``layout`` (``"periodic"`` or ``"segments"``), ``smooth_bins``,
``n_records``, ``n_blocks``, ``record_samples``, ``output_kind``; datasets ``f_hz`` (n),
``response`` and ``raw_response`` (n, N, N) complex, entry [k, i, j] the motion of axis i per
force on axis j, ``magnitude`` and ``phase`` (n, N, N), ``uncertainty`` (n, N, N) (1-sigma of
each entry of ``raw_response``), ``coherence`` (n, N) (the multiple coherence of each output)
and ``input_power`` (n, N).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sysid.checks import OUTPUT_KINDS, check_choice, check_rate
from sysid.errors import InputError
from sysid.frequency_response import (
    ESTIMATORS,
    INTERSAMPLE,
    LEAKAGE_METHODS,
    FrequencyResponse,
)
from sysid.io.hdf5 import float_attr, open_checked, safe_dataset, str_attr

__all__ = ["ARRAYS", "ETFE_SCHEMA", "ETFE_SCHEMA_VERSION", "UNITS", "dataset_units", "read_etfe", "read_matrix_etfe",
           "write_etfe", "write_matrix_etfe"]

ETFE_SCHEMA = "teleid-etfe"


ETFE_SCHEMA_VERSION = 1


UNITS = {"f_hz": "Hz", "response": "m/N", "raw_response": "m/N", "magnitude": "m/N", "phase": "rad",
         "uncertainty": "m/N", "coherence": "1", "input_power": "N^2"}


ARRAYS = tuple(UNITS)  # the datasets, one per array field of FrequencyResponse


_COUNTS = ("smooth_bins", "n_trials", "n_periods", "period_samples", "record_samples")  # whole numbers


def dataset_units(position_unit: str = "m", force_unit: str = "N") -> dict[str, str]:
    """The ``unit`` of each dataset for a response from ``force_unit`` to ``position_unit``."""
    def wrap(u: str) -> str:
        return f"({u})" if " " in u or "/" in u else u

    ratio = f"{wrap(position_unit)}/{wrap(force_unit)}"
    return {**UNITS, **{k: ratio for k in ("response", "raw_response", "magnitude", "uncertainty")},
            "input_power": f"{wrap(force_unit)}^2"}


def write_etfe(path, fr: FrequencyResponse, *, attrs: dict | None = None, force: bool = False,
               position_unit: str = "m", force_unit: str = "N") -> None:
    """Write ``fr`` atomically as a ``teleid-etfe`` HDF5 file (module docstring); ``attrs`` (provenance)
    become root attributes and may not override the schema's; the units are the log's (the model's)."""
    import h5py

    from sysid.io.atomic import write_with

    units = dataset_units(position_unit, force_unit)

    def writer(tmp):
        with h5py.File(tmp, "w") as h5:
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v
            h5.attrs["schema"] = ETFE_SCHEMA
            h5.attrs["schema_version"] = ETFE_SCHEMA_VERSION
            h5.attrs["sample_rate_hz"] = fr.sample_rate_hz
            for key in ("estimator", "leakage", "output_kind", "intersample"):
                h5.attrs[key] = getattr(fr, key)
            h5.attrs["log_smooth"] = fr.log_smooth
            h5.attrs["position_unit"] = position_unit
            h5.attrs["force_unit"] = force_unit
            for key in _COUNTS:
                h5.attrs[key] = getattr(fr, key)
            for name, unit in units.items():
                h5.create_dataset(name, data=getattr(fr, name)).attrs["unit"] = unit

    write_with(path, writer, force=force)


def read_etfe(path) -> FrequencyResponse:
    """Read and validate a ``teleid-etfe`` file back into the :class:`FrequencyResponse` it holds.

    Raises
    ------
    InputError
        A missing or unreadable file, a wrong schema or version, a missing, linked, non-numeric or
        wrongly shaped dataset, datasets of different lengths, or a bad attribute; the message names
        the file and the field.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from sysid.identification.etfe import etfe
    >>> from sysid.io.etfe_file import read_etfe, write_etfe
    >>> rng = np.random.default_rng(0)
    >>> force = rng.standard_normal((2, 4096))
    >>> position = 1e-3 * np.roll(force, 1, axis=1)  # one sample of delay
    >>> fr = etfe(force, position, 1000.0, smooth=1, leakage="none")
    >>> path = Path(tempfile.mkdtemp()) / "etfe.h5"
    >>> write_etfe(path, fr)
    >>> back = read_etfe(path)
    >>> bool(np.array_equal(back.raw_response, fr.raw_response)), back.n_trials, back.df_hz
    (True, 2, 0.244140625)
    """
    with open_checked(path, schema=ETFE_SCHEMA, version=ETFE_SCHEMA_VERSION) as h5:
        return _frequency_response(h5, Path(path))


def _frequency_response(h5, path: Path) -> FrequencyResponse:
    attrs = h5.attrs
    def real(name):
        return np.asarray(safe_dataset(h5, name, path, "")[()], dtype=float)

    def complex_(name):
        return np.asarray(safe_dataset(h5, name, path, "", kinds="c")[()], dtype=complex)

    def choice(key, choices):
        return check_choice(str_attr(attrs, key, path), choices, f"{path}: {key}", error=InputError)

    f_hz = real("f_hz")
    fr = FrequencyResponse(
        f_hz=f_hz,
        response=complex_("response"),
        magnitude=real("magnitude"),
        phase=real("phase"),
        uncertainty=real("uncertainty"),
        coherence=real("coherence"),
        raw_response=complex_("raw_response"),
        input_power=real("input_power"),
        sample_rate_hz=check_rate(float_attr(attrs, "sample_rate_hz", path), f"{path}: sample_rate_hz",
                                  error=InputError),
        estimator=choice("estimator", ESTIMATORS),
        log_smooth=bool(float_attr(attrs, "log_smooth", path)),
        leakage=choice("leakage", (*LEAKAGE_METHODS, "periodic")),
        output_kind=choice("output_kind", OUTPUT_KINDS),
        intersample=choice("intersample", INTERSAMPLE),
        **{key: _count(attrs, key, path) for key in _COUNTS},  # type: ignore[arg-type]
    )
    for name in ARRAYS:
        if getattr(fr, name).size != f_hz.size:
            raise InputError(f"{path}: {name} has {getattr(fr, name).size} values but f_hz has {f_hz.size}")
    return fr


def _count(attrs, key: str, path: Path) -> int:
    v = float_attr(attrs, key, path)
    if v < 0 or v != int(v):
        raise InputError(f"{path}: root attribute {key!r} = {v!r} must be a whole number >= 0")
    return int(v)


_MATRIX_COUNTS = ("smooth_bins", "n_records", "n_blocks", "record_samples")


def write_matrix_etfe(path, mr, *, attrs: dict | None = None, force: bool = False) -> None:
    """Write an N x N response (:class:`sysid.multiaxis.mimo_response.MatrixResponse`)
    atomically as a ``teleid-etfe`` file with ``n_axes`` (module docstring)."""
    import h5py

    from sysid.io.atomic import write_with

    def writer(tmp):
        with h5py.File(tmp, "w") as h5:
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v
            h5.attrs["schema"] = ETFE_SCHEMA
            h5.attrs["schema_version"] = ETFE_SCHEMA_VERSION
            h5.attrs["sample_rate_hz"] = mr.sample_rate_hz
            h5.attrs["n_axes"] = mr.n_axes
            h5.attrs["axis_names"] = list(mr.axis_names) or [str(i + 1) for i in range(mr.n_axes)]
            h5.attrs["estimator"] = "h1"
            h5.attrs["layout"] = mr.layout
            h5.attrs["output_kind"] = mr.output_kind
            h5.attrs["intersample"] = "zoh"
            for key in _MATRIX_COUNTS:
                h5.attrs[key] = int(getattr(mr, key))
            data = {"f_hz": mr.f_hz, "response": mr.response, "raw_response": mr.raw_response,
                    "magnitude": np.abs(mr.response), "phase": np.unwrap(np.angle(mr.response), axis=0),
                    "uncertainty": mr.uncertainty, "coherence": mr.coherence, "input_power": mr.input_power}
            for name, values in data.items():
                h5.create_dataset(name, data=values).attrs["unit"] = UNITS[name]

    write_with(path, writer, force=force)


def read_matrix_etfe(path) -> dict:
    """Read an N-axis ``teleid-etfe`` file: a dict of its datasets (``f_hz``, ``response``, ...) and
    ``n_axes``, ``axis_names``, ``sample_rate_hz``, ``layout``; every shape checked."""
    with open_checked(path, schema=ETFE_SCHEMA, version=ETFE_SCHEMA_VERSION) as h5:
        path = Path(path)
        if "n_axes" not in h5.attrs:
            raise InputError(f"{path}: a one-axis ETFE (no n_axes); read it with read_etfe")
        n = int(float_attr(h5.attrs, "n_axes", path))
        out: dict = {"n_axes": n, "sample_rate_hz": float_attr(h5.attrs, "sample_rate_hz", path),
                     "layout": str_attr(h5.attrs, "layout", path),
                     "axis_names": [v.decode() if isinstance(v, bytes) else str(v) for v in h5.attrs["axis_names"]]}
        for name in ARRAYS:
            kinds = "c" if name in ("response", "raw_response") else "fiu"
            out[name] = safe_dataset(h5, name, path, "", max_ndim=3, kinds=kinds)[()]
    nf = out["f_hz"].shape[0]
    for name in ARRAYS:
        want = (nf,) if name == "f_hz" else (nf, n) if name in ("coherence", "input_power") else (nf, n, n)
        if out[name].shape != want:
            raise InputError(f"{path}: {name} has shape {out[name].shape}, expected {want}")
    return out
