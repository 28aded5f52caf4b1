"""The cancellation filter as files: FILTER.json (write, read), a C99 header, and a Python stepper.

FILTER.json (schema ``teleid-filter``, version 1; a contract, issue 4)::

    {"schema": "teleid-filter", "schema_version": 1, "sample_rate_hz": 5000.0,
     "method": "tustin", "prewarp_hz": null,
     "b": [b0, b1, b2], "a": [1.0, a1, a2],      # powers of z^-1, lfilter's convention
     "sos": [[b0, b1, b2, 1.0, a1, a2]],          # scipy.signal.sosfilt's convention
     "input": "force [N]", "output": "position [m]",
     "reduced": {"mass": ..., "damping": ..., "stiffness": ...}, "provenance": {...}}

The filter maps the applied motor force F[k] (N) to the predicted induced motor position
x_hat[k] (m), x_hat = lfilter(b, a, F) (see :mod:`sysid.loop` for the timing convention).
:func:`load_filter` validates everything it reads (schema, finite numbers, a[0] = 1, poles inside
the unit circle) and returns a :class:`DiscreteFilter`; :func:`c_header` writes the same
recursion for a hard real-time loop.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from .discretize import DiscreteTF, check_stable
from .errors import InputError
from .files import write_json_atomic, write_text_atomic
from .models import REDUCED_PARAMETER_NAMES, ReducedModel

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
        from .loop import filter_response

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


# ---------------------------------------------------------------------------------------- FILTER.json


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
    from .files import read_json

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
    fs = _number(d["sample_rate_hz"], "sample_rate_hz", source)
    if fs <= 0:
        raise InputError(f"{source}: sample_rate_hz = {fs!r} must be positive")
    if d["method"] not in METHODS:
        raise InputError(f"{source}: method {d['method']!r} is not one of {', '.join(METHODS)}")
    prewarp = d["prewarp_hz"]
    if prewarp is not None:
        prewarp = _number(prewarp, "prewarp_hz", source)
        if not 0 < prewarp < fs / 2:
            raise InputError(f"{source}: prewarp_hz = {prewarp!r} must lie between 0 and Nyquist ({fs / 2:g} Hz)")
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
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{source}: {where} = {v!r} is not a number")
    if not math.isfinite(v):
        raise InputError(f"{source}: {where} = {v!r} is not finite")
    return float(v)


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


# ------------------------------------------------------------------------------------------ C header


_UNSAFE = re.compile(r"[^\x20-\x7e]")


def comment_safe(text, *, limit: int = 300) -> str:
    """Make a string safe inside a C block comment, on one line.

    Control characters (newlines included) and non-ASCII become ``?`` or a space, ``*/`` and ``/*``
    are broken up, ``??`` is split so no trigraph forms, and a trailing backslash cannot splice lines.
    """
    s = str(text)
    s = s.replace("\r\n", " ").replace("\n", " ").replace("\r", " ").replace("\t", " ")
    s = _UNSAFE.sub("?", s)
    while "*/" in s or "/*" in s or "??" in s:
        s = s.replace("*/", "* /").replace("/*", "/ *").replace("??", "? ?")
    s = s.replace("\\", "/")
    if len(s) > limit:
        s = s[: limit - 3] + "..."
    return s


def _c_double(v: float) -> str:
    """A C double literal that reads back to exactly ``v`` (repr is the shortest round-trip form)."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"cannot print a non-finite coefficient {v!r} in C")
    r = repr(v)
    if "e" not in r and "." not in r:
        r += ".0"
    return r


def c_header(filt: DiscreteFilter | DiscreteTF, *, model_source: str = "", reduced: ReducedModel | None = None,
             provenance: dict | None = None, guard: str = "TELEID_CANCEL_H") -> str:
    """A self-contained C99 header implementing the cancellation filter (issue 4 contract).

    The header defines ``teleid_cancel_t`` (the delay line), ``teleid_cancel_init`` and
    ``teleid_cancel_step`` (one sample: applied force [N] in, predicted induced position [m] out),
    in transposed direct form II with double arithmetic, in lfilter's order of operations (see
    :class:`DiscreteFilter`). It includes no header and calls no library function. Coefficients
    are printed with ``repr``, the shortest literal that reads back to the same double. Every
    string copied into the comment passes :func:`comment_safe`.
    """
    if isinstance(filt, DiscreteFilter):
        b, a = list(filt._b), list(filt._a)
        fs, prewarp = filt.sample_rate_hz, filt.prewarp_hz
        reduced = reduced or filt.reduced
        provenance = provenance if provenance is not None else filt.provenance
    else:
        b, a = list(filt.b), list(filt.a)
        fs, prewarp = filt.sample_rate_hz, filt.prewarp_hz
    check_stable(b, a, where="cancellation filter")
    if a[0] != 1.0:
        raise ValueError("c_header expects a normalised filter (a[0] = 1)")
    n = len(a) - 1
    if not re.fullmatch(r"[A-Z_][A-Z0-9_]*", guard):
        raise ValueError(f"include guard {guard!r} is not a valid C macro name")
    poles = np.roots(a)
    lines = [
        "/*",
        " * teleid cancellation filter: predicted induced master motion (paper Eq. 5-7).",
        " * Generated by `teleid export`; do not edit by hand.",
        " *",
        " * x_hat[k] = teleid_cancel_step(&f, F[k]): F = motor force applied in servo tick k [N],",
        " * x_hat = predicted motor position induced by it [m]; command the slave with",
        " * xc = mu * (xm - x_hat) (Eq. 5). Call once per tick, at the loop rate below.",
        " *",
        f" * Sample rate: {_c_double(fs)} Hz",
        f" * Method: Tustin (bilinear), prewarp: {'none' if prewarp is None else _c_double(prewarp) + ' Hz'}",
    ]
    if reduced is not None:
        lines += [
            " * Reduced model Ghat(s) = 1 / (m s^2 + b s + k):",
            f" *   m = {_c_double(reduced.mass)} kg, b = {_c_double(reduced.damping)} N s/m, "
            f"k = {_c_double(reduced.stiffness)} N/m",
            f" *   resonance {reduced.resonance_hz:.6g} Hz, damping ratio {reduced.damping_ratio:.6g}",
        ]
    lines.append(" * Poles (z): " + ", ".join(f"{p.real:.9g}{p.imag:+.9g}j (|p| = {abs(p):.12g})" for p in poles))
    lines.append(" * b (z^-1 powers): " + ", ".join(_c_double(v) for v in b))
    lines.append(" * a (z^-1 powers): " + ", ".join(_c_double(v) for v in a))
    if model_source:
        lines.append(f" * Model file: {comment_safe(model_source)}")
    for key, value in (provenance or {}).items():
        if isinstance(value, (dict, list)):
            value = json.dumps(value, sort_keys=True)
        lines.append(f" * {comment_safe(key, limit=40)}: {comment_safe(value)}")
    lines += [
        " *",
        " * Transposed direct form II, double precision, no allocation, no library calls:",
        " *   y = s[0] + b[0] x;  s[i] = s[i+1] + x b[i+1] - y a[i+1];  s[n-1] = x b[n] - y a[n]",
        " * (the order of operations of scipy.signal.lfilter, which it reproduces).",
        " */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define TELEID_CANCEL_ORDER {n}",
        f"#define TELEID_CANCEL_SAMPLE_RATE_HZ {_c_double(fs)}",
        "",
        "typedef struct {",
        f"    double s[{max(n, 1)}]; /* delay-line state */",
        "} teleid_cancel_t;",
        "",
        "/* Put the filter at rest (zero state). */",
        "static inline void teleid_cancel_init(teleid_cancel_t *f)",
        "{",
        "    int i;",
        f"    for (i = 0; i < {max(n, 1)}; ++i) {{",
        "        f->s[i] = 0.0;",
        "    }",
        "}",
        "",
        "/* One servo tick: applied force [N] -> predicted induced motor position [m]. */",
        "static inline double teleid_cancel_step(teleid_cancel_t *f, double force)",
        "{",
        f"    static const double b[{n + 1}] = {{{', '.join(_c_double(v) for v in b)}}};",
        f"    static const double a[{n + 1}] = {{{', '.join(_c_double(v) for v in a)}}};",
    ]
    if n == 0:
        lines += ["    (void)a;", "    (void)f;", "    return b[0] * force;", "}"]
    else:
        lines += ["    const double y = f->s[0] + b[0] * force;"]
        if n > 1:
            lines += [
                "    int i;",
                f"    for (i = 0; i < {n - 1}; ++i) {{",
                "        f->s[i] = f->s[i + 1] + force * b[i + 1] - y * a[i + 1];",
                "    }",
            ]
        lines += [f"    f->s[{n - 1}] = force * b[{n}] - y * a[{n}];", "    return y;", "}"]
    lines += ["", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def write_c_header(path, text: str, *, force: bool = False) -> None:
    write_text_atomic(path, text, force=force)
