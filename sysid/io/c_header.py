"""The cancellation filter as a self-contained C99 header for a hard real-time loop.

Every name the header defines carries its prefix (``--prefix``, default from the header's file name):
one program can include one header per axis, each with its own coefficients.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np

from sysid.chain import DrivePole
from sysid.errors import ParameterError
from sysid.io.atomic import write_text_atomic
from sysid.sampled import DiscreteFilter, check_stable

__all__ = ["C_TYPES", "c_header", "c_literal", "c_prefix", "check_prefix", "comment_safe", "delay_macro",
           "deviation_text", "round_up", "write_c_header"]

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


def _c_float(v: float) -> str:
    """A C float literal (``f`` suffix) that reads back to exactly float32(v): the shortest repr of the
    rounded value, which round-trips through float32 as it does through double."""
    v32 = np.float32(v)
    if not np.isfinite(v32):
        raise ValueError(f"coefficient {v!r} does not fit a C float")
    r = repr(float(v32))
    for digits in range(6, 10):  # the shortest form that reads back to the same float32
        candidate = f"{float(v32):.{digits}g}"
        if np.float32(float(candidate)) == v32:
            r = candidate
            break
    if "e" not in r and "." not in r:
        r += ".0"
    return r + "f"


C_TYPES = ("double", "float")


def c_literal(v: float, c_type: str = "double") -> str:
    """``v`` as a C literal of ``c_type`` that reads back to exactly the value the header computes with:
    the shortest round-trip double, or the shortest float (``f`` suffix) that reads back to float32(v)."""
    if c_type not in C_TYPES:
        raise ParameterError(f"c_type {c_type!r} is not one of {', '.join(C_TYPES)}")
    return _c_double(v) if c_type == "double" else _c_float(v)


def round_up(x: float, digits: int = 2) -> float:
    """``x`` rounded up to ``digits`` significant digits (a printed bound never below the measurement)."""
    if not (math.isfinite(x) and x > 0):
        return x
    scale = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    return math.ceil(x / scale * (1 - 1e-12)) * scale


def deviation_text(deviation: tuple[float, float]) -> str:
    """The float filter's worst deviation (:func:`sysid.sampled.float32_deviation`) as printed in the
    header's comment and by ``teleid export``, each figure rounded up."""
    worst, rel = deviation
    return (f"{round_up(worst):.2g} per unit rms of a random force over 100000 ticks "
            f"({round_up(rel):.2g} of the largest output)")


def c_prefix(name: str) -> str:
    """A C identifier prefix from a header's file name: ``teleid_cancel.h`` -> ``teleid_cancel``,
    ``axis-2.h`` -> ``axis_2`` (lower case; characters other than letters, digits and ``_`` become ``_``,
    a leading digit gets ``h_``)."""
    stem = re.sub(r"[^0-9A-Za-z_]", "_", name.rsplit("/", 1)[-1].split(".", 1)[0]).lower()
    stem = re.sub(r"_+", "_", stem).strip("_") or "teleid_cancel"
    return "h_" + stem if stem[0].isdigit() else stem


def check_prefix(prefix: str) -> str:
    """``prefix`` if it is a valid C identifier prefix: a letter or ``_`` then letters, digits, ``_``."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,62}", prefix or ""):
        raise ParameterError(f"prefix {prefix!r} is not a C identifier (letters, digits, _; not starting "
                             "with a digit; at most 63 characters)")
    return prefix


def c_header(filt: DiscreteFilter, *, model_source: str = "", provenance: dict | None = None,
             prefix: str = "teleid_cancel", c_type: str = "double",
             float_deviation: tuple[float, float] | None = None, units: dict | None = None) -> str:
    """A self-contained C99 header implementing the cancellation filter.

    Parameters
    ----------
    filt : DiscreteFilter
        Normalised (a[0] = 1), stable.
    model_source : str
        The MODEL.json it came from, for the comment.
    provenance : dict, optional
        Written into the comment, each value through :func:`comment_safe`.
    prefix : str
        Names everything the header defines, so one program can include one header per axis:
        the type ``<prefix>_t``, the functions ``<prefix>_init`` and ``<prefix>_step``, the macros
        ``<PREFIX>_ORDER``, ``<PREFIX>_SAMPLE_RATE_HZ``, ``<PREFIX>_DELAY_SAMPLES`` and the include
        guard ``<PREFIX>_H`` (upper case).
    c_type : {"double", "float"}
        The arithmetic: ``float`` for microcontrollers without a double unit, its coefficients
        rounded to float32.
    float_deviation : (worst, relative), optional
        For ``float``: :func:`sysid.sampled.float32_deviation`, written into the comment.
    units : dict, optional
        The model's units (MODEL.json ``units``: ``force``, ``position``, ``mass``, ``damping``,
        ``stiffness``), named in the comments; default N, m, kg, N s/m, N/m.

    Notes
    -----
    Transposed direct form II in lfilter's order of operations (:func:`sysid.sampled.tdf2_step`);
    no header included, no library function called. Double coefficients are printed with
    ``repr``, the shortest literal that reads back to the same double; float ones with the shortest
    that reads back to the same float32.
    """
    check_stable(filt.b, filt.a, where="cancellation filter")
    if filt.a[0] != 1.0:
        raise ValueError("c_header expects a normalised filter (a[0] = 1)")
    if c_type not in C_TYPES:
        raise ParameterError(f"c_type {c_type!r} is not one of {', '.join(C_TYPES)}")
    name = check_prefix(prefix)
    u = {"force": "N", "position": "m", "mass": "kg", "damping": "N s/m", "stiffness": "N/m", **(units or {})}
    for key, value in u.items():
        u[key] = comment_safe(value, limit=32)
    comment = _comment_lines(filt, name, c_type, float_deviation, model_source, provenance, u)
    return "\n".join([*comment, *_code_lines(filt, name, c_type, u)])


def _comment_value(value) -> str:
    """A provenance value as the comment shows it: text as it is, anything else as JSON (true, null,
    numbers, lists), never a Python literal."""
    if isinstance(value, str):
        return value
    return json.dumps(value, sort_keys=True)


def delay_macro(delay_samples: float) -> str:
    """The ``<PREFIX>_DELAY_SAMPLES`` value: an integer literal where the delay is whole samples
    (within 1e-9 of one), else the double literal of the fractional delay."""
    whole = round(delay_samples)
    if abs(delay_samples - whole) <= 1e-9 * max(1.0, abs(delay_samples)):
        return str(int(whole))
    return _c_double(delay_samples)


def _comment_lines(filt: DiscreteFilter, name: str, c_type: str, float_deviation, model_source: str,
                   provenance: dict | None, u: dict) -> list[str]:
    """The header's opening comment: how to call the filter, what it was made from, its coefficients."""
    fs, prewarp, reduced, chain = filt.sample_rate_hz, filt.prewarp_hz, filt.reduced, filt.chain
    method = {"tustin": "Tustin (bilinear)", "zoh": "exact zero-order hold of the delayed chain"}.get(filt.method,
                                                                                                       filt.method)
    lines = [
        "/*",
        " * teleid cancellation filter: predicted induced master motion (paper Eq. 5-7).",
        " * Generated by `teleid export`; do not edit by hand.",
        " *",
        f" * x_hat[k] = {name}_step(&f, F[k]): F = motor force applied in servo tick k [{u['force']}],",
        f" * x_hat = predicted motor position induced by it [{u['position']}]; command the slave with",
        " * xc = mu * (xm - x_hat) (Eq. 5). Call once per tick, at the loop rate below, with the force",
        " * the motor applies this tick (with d ticks of loop delay: the command of d ticks ago).",
        " *",
        f" * Sample rate: {_c_double(fs)} Hz",
        f" * Method: {method}, prewarp: {'none' if prewarp is None else _c_double(prewarp) + ' Hz'}",
    ]
    pole = None if chain is None else chain.get(DrivePole)
    if chain is not None and (chain.delay_s > 0 or pole is not None):
        lines.append(f" * Delay carried: {_c_double(filt.delay_s)} s = {filt.delay_s * fs:.6g} samples (leading "
                     "zeros of b and its fraction); drive pole: "
                     + ("none" if pole is None else f"{_c_double(pole.values()[0])} Hz"))
    if reduced is not None:
        lines += [
            " * Reduced model Ghat(s) = 1 / (m s^2 + b s + k):",
            f" *   m = {_c_double(reduced.mass)} {u['mass']}, b = {_c_double(reduced.damping)} {u['damping']}, "
            f"k = {_c_double(reduced.stiffness)} {u['stiffness']}",
            f" *   resonance {reduced.resonance_hz:.6g} Hz, damping ratio {reduced.damping_ratio:.6g}",
        ]
    lines.append(" * Poles (z): " + ", ".join(f"{p.real:.9g}{p.imag:+.9g}j (|p| = {abs(p):.12g})"
                                            for p in np.roots(filt.a) if p != 0))
    lines.append(" * b (z^-1 powers): " + ", ".join(_c_double(v) for v in filt.b))
    lines.append(" * a (z^-1 powers): " + ", ".join(_c_double(v) for v in filt.a))
    if c_type == "float":
        lines.append(" * Arithmetic: float (coefficients rounded to float32).")
        if float_deviation is not None:
            lines.append(f" * Worst deviation from the double filter: {deviation_text(float_deviation)}.")
    if model_source:
        lines.append(f" * Model file: {comment_safe(model_source)}")
    for key, value in (provenance or {}).items():
        lines.append(f" * {comment_safe(key, limit=40)}: {comment_safe(_comment_value(value))}")
    return [
        *lines,
        " *",
        f" * Transposed direct form II, {c_type} precision, no allocation, no library calls:",
        " *   y = s[0] + b[0] x;  s[i] = s[i+1] + x b[i+1] - y a[i+1];  s[n-1] = x b[n] - y a[n]",
        " * (the order of operations of scipy.signal.lfilter, which it reproduces).",
        " */",
    ]


def _code_lines(filt: DiscreteFilter, name: str, c_type: str, u: dict) -> list[str]:
    """The guarded macros, the state type and the init and step functions (transposed direct form II)."""
    b, a = [float(v) for v in filt.b], [float(v) for v in filt.a]
    macro, T = name.upper(), c_type
    lit = _c_double if c_type == "double" else _c_float
    n = len(a) - 1
    guard = f"{macro}_H"
    lines = [
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define {macro}_ORDER {n}",
        f"#define {macro}_SAMPLE_RATE_HZ {_c_double(filt.sample_rate_hz)}",
        f"#define {macro}_DELAY_SAMPLES {delay_macro(filt.delay_s * filt.sample_rate_hz)}",
        "",
        "typedef struct {",
        f"    {T} s[{max(n, 1)}]; /* delay-line state */",
        f"}} {name}_t;",
        "",
        "/* Put the filter at rest (zero state). */",
        f"static inline void {name}_init({name}_t *f)",
        "{",
        "    int i;",
        f"    for (i = 0; i < {max(n, 1)}; ++i) {{",
        f"        f->s[i] = {lit(0.0)};",
        "    }",
        "}",
        "",
        f"/* One servo tick: applied force [{u['force']}] -> predicted induced motor position [{u['position']}]. */",
        f"static inline {T} {name}_step({name}_t *f, {T} force)",
        "{",
        f"    static const {T} b[{n + 1}] = {{{', '.join(lit(v) for v in b)}}};",
        f"    static const {T} a[{n + 1}] = {{{', '.join(lit(v) for v in a)}}};",
    ]
    if n == 0:
        lines += ["    (void)a;", "    (void)f;", "    return b[0] * force;", "}"]
    else:
        lines += [f"    const {T} y = f->s[0] + b[0] * force;"]
        if n > 1:
            lines += [
                "    int i;",
                f"    for (i = 0; i < {n - 1}; ++i) {{",
                "        f->s[i] = f->s[i + 1] + force * b[i + 1] - y * a[i + 1];",
                "    }",
            ]
        lines += [f"    f->s[{n - 1}] = force * b[{n}] - y * a[{n}];", "    return y;", "}"]
    return [*lines, "", f"#endif /* {guard} */", ""]


def write_c_header(path, text: str, *, force: bool = False) -> None:
    """Write the header text of :func:`c_header` atomically."""
    write_text_atomic(path, text, force=force)

