"""FILTER.json, the cancellation filter ``teleid export`` writes: its schema, writer and validating reader.

Schema ``teleid-filter``, version 1::

    {"schema": "teleid-filter", "schema_version": 1, "sample_rate_hz": 5000.0,
     "method": "tustin", "prewarp_hz": null,
     "b": [b0, b1, b2], "a": [1.0, a1, a2],      # powers of z^-1, lfilter's convention
     "sos": [[b0, b1, b2, 1.0, a1, a2]],          # scipy.signal.sosfilt's convention
     "input": "force [N]", "output": "position [m]",
     "reduced": {"mass": ..., "damping": ..., "stiffness": ...}, "provenance": {...}}

The filter maps the applied motor force F[k] (N) to the predicted induced motor position
x_hat[k] (m), x_hat = lfilter(b, a, F) (see :mod:`sysid.teleoperation.internal_loop` for the timing
convention). :func:`load_filter` validates everything it reads (schema, finite numbers, a[0] = 1,
poles inside the unit circle) and returns a :class:`sysid.sampled.DiscreteFilter`, which steps the
same recursion as the C header of :mod:`sysid.io.c_header`.
"""

from __future__ import annotations

import numpy as np

from sysid.checks import check_choice, check_number, check_prewarp, check_rate
from sysid.errors import InputError
from sysid.io.atomic import read_json, write_json_atomic
from sysid.models import REDUCED_PARAMETER_NAMES, ReducedModel
from sysid.sampled import DiscreteFilter, check_stable

__all__ = [
    "FILTER_SCHEMA",
    "FILTER_SCHEMA_VERSION",
    "MAX_FILTER_BYTES",
    "MAX_ORDER",
    "METHODS",
    "filter_dict",
    "filter_from_dict",
    "load_filter",
    "write_filter",
]

FILTER_SCHEMA = "teleid-filter"


FILTER_SCHEMA_VERSION = 1


METHODS = ("tustin",)


MAX_ORDER = 32  # far above the second order we write; bounds what a hostile file can make us do


MAX_FILTER_BYTES = 1024 * 1024


def filter_dict(filt: DiscreteFilter, *, provenance: dict | None = None, position_unit: str = "m",
                force_unit: str = "N") -> dict:
    """The FILTER.json object for a cancellation filter (module docstring); ``input`` and ``output``
    name the units of the model it came from (m and N unless the log said otherwise), ``reduced`` is
    the filter's own model."""
    from scipy.signal import tf2sos

    check_stable(filt.b, filt.a, where="cancellation filter")
    sos = tf2sos(filt.b, filt.a)
    return {
        "schema": FILTER_SCHEMA,
        "schema_version": FILTER_SCHEMA_VERSION,
        "sample_rate_hz": float(filt.sample_rate_hz),
        "method": filt.method,
        "prewarp_hz": filt.prewarp_hz,
        "b": [float(v) for v in filt.b],
        "a": [float(v) for v in filt.a],
        "sos": [[float(v) for v in row] for row in sos],
        "input": f"force [{force_unit}]",
        "output": f"position [{position_unit}]",
        "reduced": None if filt.reduced is None else filt.reduced.parameters(),
        "provenance": dict(provenance or {}),
    }


def write_filter(path, filt: DiscreteFilter, *, provenance: dict | None = None, force: bool = False,
                 position_unit: str = "m", force_unit: str = "N") -> dict:
    """Write FILTER.json atomically; return the object written."""
    d = filter_dict(filt, provenance=provenance, position_unit=position_unit, force_unit=force_unit)
    write_json_atomic(path, d, force=force)
    return d


def load_filter(path) -> DiscreteFilter:
    """Read and validate a FILTER.json file.

    Raises
    ------
    InputError
        A missing or malformed file, wrong schema or version, a non-finite or non-numeric
        coefficient, a[0] != 1, b and a of different lengths, ``sos`` disagreeing with (b, a), or a
        pole on or outside the unit circle; the message names the file and the field.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from sysid.cancellation.filter_design import discretize_reduced
    >>> from sysid.io.filter_file import load_filter, write_filter
    >>> from sysid.models import ReducedModel
    >>> path = Path(tempfile.mkdtemp()) / "filter.json"
    >>> _ = write_filter(path, discretize_reduced(ReducedModel(0.12, 5.4, 24_500.0), 5000.0))
    >>> filt = load_filter(path)
    >>> filt.sample_rate_hz, filt.order, filt.reduced.mass
    (5000.0, 2, 0.12)
    >>> y = filt.step(1.0)  # the predicted induced position for 1 N applied this tick
    """
    d = read_json(path, what="filter", max_bytes=MAX_FILTER_BYTES)
    return filter_from_dict(d, source=str(path))


def filter_from_dict(d, *, source: str = "filter") -> DiscreteFilter:
    """Validate a parsed FILTER.json object and build its :class:`~sysid.sampled.DiscreteFilter`."""
    if not isinstance(d, dict):
        raise InputError(f"{source}: expected a JSON object at the top level")
    if d.get("schema") != FILTER_SCHEMA:
        raise InputError(f"{source}: schema is {d.get('schema')!r}, expected {FILTER_SCHEMA!r}")
    version = d.get("schema_version")
    if isinstance(version, bool) or version != FILTER_SCHEMA_VERSION:
        raise InputError(f"{source}: schema_version {version!r} is not supported (expected {FILTER_SCHEMA_VERSION})")
    for key in ("sample_rate_hz", "method", "prewarp_hz", "b", "a"):
        if key not in d:
            raise InputError(f"{source}: missing key {key!r}")
    fs = check_rate(d["sample_rate_hz"], f"{source}: sample_rate_hz", error=InputError)
    check_choice(d["method"], METHODS, f"{source}: method", error=InputError)
    prewarp = check_prewarp(d["prewarp_hz"], fs, f"{source}: prewarp_hz", error=InputError)
    b = _coefficients(d["b"], "b", source)
    a = _coefficients(d["a"], "a", source)
    if len(a) != len(b):
        raise InputError(f"{source}: b has {len(b)} coefficients but a has {len(a)}; they must match")
    if a[0] != 1.0:
        raise InputError(f"{source}: a[0] = {float(a[0])!r} must be 1 (lfilter's normalised convention)")
    check_stable(b, a, where=f"{source}: filter", error=InputError)
    if "sos" in d and d["sos"] is not None:
        _check_sos(d["sos"], b, a, source)
    reduced = None
    if d.get("reduced") is not None:
        r = d["reduced"]
        if not isinstance(r, dict):
            raise InputError(f"{source}: reduced must be a JSON object or null")
        vals = {}
        for key in REDUCED_PARAMETER_NAMES:
            if key not in r:
                raise InputError(f"{source}: missing key 'reduced.{key}'")
            vals[key] = _number(r[key], f"reduced.{key}", source)
        reduced = ReducedModel(**vals)
    return DiscreteFilter(b, a, fs, method=d["method"], prewarp_hz=prewarp, reduced=reduced)


def _number(v, where: str, source: str) -> float:
    return check_number(v, f"{source}: {where}", error=InputError)


def _coefficients(v, where: str, source: str) -> np.ndarray:
    if not isinstance(v, list) or not v:
        raise InputError(f"{source}: {where} must be a non-empty list of numbers")
    if len(v) > MAX_ORDER + 1:
        raise InputError(f"{source}: {where} has {len(v)} coefficients (at most {MAX_ORDER + 1} supported)")
    return np.array([_number(c, f"{where}[{i}]", source) for i, c in enumerate(v)])


def _check_sos(sos, b, a, source: str) -> None:
    if not isinstance(sos, list) or not all(isinstance(r, list) and len(r) == 6 for r in sos) or not sos:
        raise InputError(f"{source}: sos must be a list of sections of 6 numbers each")
    rows = np.array([[_number(c, f"sos[{i}][{j}]", source) for j, c in enumerate(r)] for i, r in enumerate(sos)])
    from scipy.signal import sos2tf

    bs, as_ = sos2tf(rows)
    n = max(len(bs), len(b))
    pad = lambda c: np.concatenate([c, np.zeros(n - len(c))])  # noqa: E731
    scale = max(np.max(np.abs(b)), np.max(np.abs(a)))
    # sos and (b, a) are two roundings of one filter: they must agree to float precision.
    if not (np.allclose(pad(bs), pad(b), rtol=1e-9, atol=1e-12 * scale)
            and np.allclose(pad(as_), pad(a), rtol=1e-9, atol=1e-12)):
        raise InputError(f"{source}: sos does not describe the same filter as b and a")

