"""The cancellation filter as files: FILTER.json (write, read), a C99 header, and a Python stepper.

FILTER.json (schema ``teleid-filter``, version 1; a contract, issue 4)::

    {"schema": "teleid-filter", "schema_version": 1, "sample_rate_hz": 5000.0,
     "method": "tustin", "prewarp_hz": null,
     "b": [b0, b1, b2], "a": [1.0, a1, a2],      # powers of z^-1, lfilter's convention
     "sos": [[b0, b1, b2, 1.0, a1, a2]],          # scipy.signal.sosfilt's convention
     "input": "force [N]", "output": "position [m]",
     "reduced": {"mass": ..., "damping": ..., "stiffness": ...}, "provenance": {...}}

The filter maps the applied motor force F[k] (N) to the predicted induced motor position
x_hat[k] (m), x_hat = lfilter(b, a, F) (see :mod:`sysid.teleoperation.internal_loop` for the timing convention).
:func:`load_filter` validates everything it reads (schema, finite numbers, a[0] = 1, poles inside
the unit circle) and returns a :class:`DiscreteFilter`; :func:`c_header` writes the same
recursion for a hard real-time loop.
"""

from __future__ import annotations

import numpy as np

from sysid.checks import check_choice, check_number, check_prewarp, check_rate
from sysid.errors import InputError
from sysid.io.atomic import write_json_atomic
from sysid.models import REDUCED_PARAMETER_NAMES, ReducedModel
from sysid.sampled import DiscreteTF, check_stable

FILTER_SCHEMA = "teleid-filter"


FILTER_SCHEMA_VERSION = 1


METHODS = ("tustin",)


MAX_ORDER = 32  # far above the second order we write; bounds what a hostile file can make us do


MAX_FILTER_BYTES = 1024 * 1024


class DiscreteFilter:
    """A loaded cancellation filter that can be evaluated, or stepped sample by sample.

    Parameters
    ----------
    b, a : array_like
        Coefficients in powers of z^-1, a[0] = 1 (checked), poles inside the unit circle (checked).
    sample_rate_hz : float
    prewarp_hz : float or None
    reduced : ReducedModel or None
        The model the filter was made from, if known.

    Notes
    -----
    :meth:`step` runs the transposed direct form II, in the same order of operations as
    ``scipy.signal.lfilter`` and the generated C code (so all three agree to the last bit)::

        y    = s[0] + b[0] x
        s[i] = s[i+1] + x b[i+1] - y a[i+1]   (i = 0 .. n-2)
        s[n-1] = x b[n] - y a[n]

    The state ``s`` is the one mutable part; :meth:`reset` zeroes it. :meth:`lfilter` is stateless.
    """

    def __init__(self, b, a, sample_rate_hz: float, *, prewarp_hz=None, reduced: ReducedModel | None = None,
                 method: str = "tustin", provenance: dict | None = None):
        b = np.array(b, dtype=float)
        a = np.array(a, dtype=float)
        check_stable(b, a, where="filter")
        if a[0] != 1.0:
            b, a = b / a[0], a / a[0]
        n = max(len(a), len(b))
        self.b = np.concatenate([b, np.zeros(n - len(b))])
        self.a = np.concatenate([a, np.zeros(n - len(a))])
        self.b.flags.writeable = False
        self.a.flags.writeable = False
        self.sample_rate_hz = float(sample_rate_hz)
        self.prewarp_hz = prewarp_hz
        self.reduced = reduced
        self.method = method
        self.provenance = dict(provenance or {})
        self._b = [float(v) for v in self.b]
        self._a = [float(v) for v in self.a]
        self._s = [0.0] * (n - 1)

    @property
    def order(self) -> int:
        return len(self.a) - 1

    @property
    def state(self) -> np.ndarray:
        """A copy of the delay-line state s (length ``order``)."""
        return np.array(self._s)

    def poles(self) -> np.ndarray:
        return np.roots(self.a)

    def response(self, f_hz) -> np.ndarray:
        """H(e^{j 2 pi f / fs}) [m/N] at the frequencies ``f_hz``."""
        from sysid.sampled import filter_response

        return filter_response(self.b, self.a, f_hz, self.sample_rate_hz)

    def reset(self) -> None:
        """Zero the state (the filter at rest)."""
        self._s = [0.0] * self.order

    def step(self, force: float) -> float:
        """Advance one sample: the predicted induced position x_hat[k] for the applied force F[k]."""
        x = float(force)
        b, a, s = self._b, self._a, self._s
        n = len(s)
        if n == 0:
            return b[0] * x
        y = s[0] + b[0] * x
        for i in range(n - 1):
            s[i] = s[i + 1] + x * b[i + 1] - y * a[i + 1]
        s[n - 1] = x * b[n] - y * a[n]
        return y

    def lfilter(self, force_n) -> np.ndarray:
        """Filter a whole force sequence from rest (``scipy.signal.lfilter(b, a, force_n)``)."""
        from scipy.signal import lfilter

        return lfilter(self.b, self.a, np.asarray(force_n, dtype=float), axis=-1)

    def as_tf(self) -> DiscreteTF:
        return DiscreteTF(tuple(self._b), tuple(self._a), self.sample_rate_hz, self.method, self.prewarp_hz)

    def __repr__(self) -> str:
        return (f"DiscreteFilter(b={self._b!r}, a={self._a!r}, sample_rate_hz={self.sample_rate_hz!r}, "
                f"prewarp_hz={self.prewarp_hz!r})")


def filter_dict(tf: DiscreteTF, *, reduced: ReducedModel | None, provenance: dict | None = None,
                position_unit: str = "m", force_unit: str = "N") -> dict:
    """The FILTER.json object for a discretised cancellation filter (module docstring); ``input`` and
    ``output`` name the units of the model it came from (m and N unless the log said otherwise)."""
    from scipy.signal import tf2sos

    check_stable(tf.b, tf.a, where="cancellation filter")
    sos = tf2sos(np.array(tf.b), np.array(tf.a))
    return {
        "schema": FILTER_SCHEMA,
        "schema_version": FILTER_SCHEMA_VERSION,
        "sample_rate_hz": float(tf.sample_rate_hz),
        "method": tf.method,
        "prewarp_hz": tf.prewarp_hz,
        "b": [float(v) for v in tf.b],
        "a": [float(v) for v in tf.a],
        "sos": [[float(v) for v in row] for row in sos],
        "input": f"force [{force_unit}]",
        "output": f"position [{position_unit}]",
        "reduced": None if reduced is None else reduced.parameters(),
        "provenance": dict(provenance or {}),
    }


def write_filter(path, tf: DiscreteTF, *, reduced: ReducedModel | None, provenance: dict | None = None,
                 force: bool = False, position_unit: str = "m", force_unit: str = "N") -> dict:
    """Write FILTER.json atomically (refusing an unstable filter); return the object written."""
    d = filter_dict(tf, reduced=reduced, provenance=provenance, position_unit=position_unit, force_unit=force_unit)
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
    """
    from sysid.io.atomic import read_json

    src = str(path)
    d = read_json(path, what="filter", max_bytes=MAX_FILTER_BYTES)
    return filter_from_dict(d, source=src)


def filter_from_dict(d, *, source: str = "filter") -> DiscreteFilter:
    """Validate a parsed FILTER.json object and build the :class:`DiscreteFilter`."""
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
    prov = d.get("provenance") if isinstance(d.get("provenance"), dict) else {}
    return DiscreteFilter(b, a, fs, prewarp_hz=prewarp, reduced=reduced, method=d["method"], provenance=prov)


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

