"""FILTER.json, the cancellation filter ``teleid export`` writes: its schema, writer and validating reader.

Schema ``teleid-filter``, version 1::

    {"schema": "teleid-filter", "schema_version": 1, "sample_rate_hz": 5000.0,
     "method": "tustin", "prewarp_hz": null,
     "b": [b0, b1, b2], "a": [1.0, a1, a2],      # powers of z^-1, lfilter's convention
     "sos": [[b0, b1, b2, 1.0, a1, a2]],          # scipy.signal.sosfilt's convention
     "input": "force [N]", "output": "position [m]", "units": {"force": "N", "position": "m"},
     "reduced": {"mass": ..., "damping": ..., "stiffness": ..., "antiresonance": null},
     "delay_s": 0.0, "delay_samples": 0.0, "drive_pole_hz": null, "drive_rolloff": null,
     "chain": {"delay_s": ..., "drive_pole_hz": ..., "drive_rolloff": ..., "sensor_latency_s": ...,
               "polarity": 1, "sensor_gain": ..., "sensor_highpass": ..., "sensor_lowpass": ...,
               "delay_in_filter": true},
     "provenance": {...}}

``method`` is ``"tustin"`` (a bare reduced model, paper Sec. 6) or ``"zoh"`` (the exact
zero-order-hold discretisation of a reduced model with a delay, a drive pole or a roll-off).
``delay_s``, ``drive_pole_hz`` and ``drive_rolloff`` (null or ``{"hz", "damping_ratio"}``) are what
the filter carries: the delay is inside ``b`` (``delay_samples`` = delay_s x sample_rate_hz: its
whole samples are leading zeros of ``b`` beyond the one every prediction has, its fraction is in
the other coefficients), so (b, a) keep lfilter's convention. ``reduced.antiresonance`` (null, or
``{"hz", "damping_ratio", "leak_hz"}``) is the model's antiresonance factor, inside (b, a) too.
``chain`` is the reduced model's measurement chain as fitted (the sensor's latency, gain,
polarity, high-pass and low-pass are recorded there only: the filter never carries them), and
whether its delay was put in the filter (``teleid export --without-delay`` leaves it out).

The filter maps the applied motor force F[k] (N) to the predicted induced motor position
x_hat[k] (m), x_hat = lfilter(b, a, F), or the model's units as ``units`` says (``input`` and
``output`` say the same in words; a file without ``units`` is read from them, else in N and m)
(see :mod:`sysid.teleoperation.internal_loop` for the timing
convention). :func:`load_filter` validates everything it reads (schema, finite numbers, a[0] = 1,
poles inside the unit circle) and returns a :class:`sysid.sampled.DiscreteFilter`, which steps the
same recursion as the C header of :mod:`sysid.io.c_header`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from sysid.chain import Antiresonance, Chain, Delay, DrivePole, DriveRolloff
from sysid.checks import check_choice, check_number, check_prewarp, check_rate
from sysid.errors import InputError, ParameterError
from sysid.io.atomic import read_json, write_json_atomic
from sysid.models import REDUCED_PARAMETER_NAMES, ReducedModel
from sysid.sampled import DiscreteFilter, check_stable

__all__ = [
    "filter_sos",
    "FILTER_SCHEMA",
    "FILTER_SCHEMA_VERSION",
    "MAX_FILTER_BYTES",
    "MAX_ORDER",
    "METHODS",
    "FilterFile",
    "filter_dict",
    "filter_from_dict",
    "filter_units",
    "load_filter",
    "load_filter_file",
    "write_filter",
]

FILTER_SCHEMA = "teleid-filter"


FILTER_SCHEMA_VERSION = 1


METHODS = ("tustin", "zoh")


# A 3 ms delay at 40 kHz is 120 samples of leading zeros on a third-order filter; 1024 leaves room
# for a 25 ms delay there and bounds what a hostile file can make us do.
MAX_ORDER = 1024


MAX_FILTER_BYTES = 1024 * 1024


def filter_dict(filt: DiscreteFilter, *, provenance: dict | None = None, position_unit: str = "m",
                force_unit: str = "N", model_chain: Chain | None = None) -> dict:
    """The FILTER.json object for a cancellation filter (module docstring); ``input`` and ``output``
    name the units of the model it came from (m and N unless the log said otherwise), ``reduced`` is
    the filter's own model, ``model_chain`` the chain fitted with it (default: what the filter
    carries)."""
    check_stable(filt.b, filt.a, where="cancellation filter")
    carried = filt.chain or Chain()
    fitted = carried if model_chain is None else model_chain
    keys = carried.to_dict()
    chain = {k: v for k, v in fitted.to_dict().items() if k != Antiresonance.KEY}
    return {
        "schema": FILTER_SCHEMA,
        "schema_version": FILTER_SCHEMA_VERSION,
        "sample_rate_hz": float(filt.sample_rate_hz),
        "method": filt.method,
        "prewarp_hz": filt.prewarp_hz,
        "b": [float(v) for v in filt.b],
        "a": [float(v) for v in filt.a],
        "sos": [[float(v) for v in row] for row in filter_sos(filt.b, filt.a)],
        "input": f"force [{force_unit}]",
        "output": f"position [{position_unit}]",
        "units": {"force": force_unit, "position": position_unit},
        "reduced": None if filt.reduced is None else {**filt.reduced.parameters(),
                                                      "antiresonance": keys[Antiresonance.KEY]},
        "delay_s": float(carried.delay_s),
        "delay_samples": float(carried.delay_s * filt.sample_rate_hz),
        "drive_pole_hz": keys[DrivePole.KEY],
        "drive_rolloff": keys[DriveRolloff.KEY],
        "chain": {**chain, "delay_in_filter": bool(carried.delay_s > 0 or fitted.delay_s == 0)},
        "provenance": dict(provenance or {}),
    }


def filter_sos(b, a) -> np.ndarray:
    """Second-order sections (scipy.signal.sosfilt's convention) of the filter b(z^-1)/a(z^-1).

    Notes
    -----
    b = [0] * d + b' (the delay's leading zeros) and a = a' + [0, ...]: the sections are those of
    ``scipy.signal.tf2sos`` for the rational part b'/a' followed by d / 2 sections z^-2 =
    [0, 0, 1, 1, 0, 0] (and one z^-1 = [0, 1, 0, 1, 0, 0] for odd d), which is exact; ``tf2sos`` of
    the whole (b, a) would factor a polynomial with a hundred roots at the origin and lose the filter.
    """
    import warnings

    from scipy.signal import BadCoefficients, tf2sos

    b = np.asarray(b, dtype=float)
    a = np.asarray(a, dtype=float)
    d = int(np.flatnonzero(b)[0]) if np.any(b) else 0
    b_rat = np.trim_zeros(b[d:], "b")
    a_rat = np.trim_zeros(a, "b")
    # tf2sos normalises with an absolute threshold: a numerator's coefficient below 1e-14 counts as a
    # leading zero and is dropped, which advances the filter by a sample (a delay just short of a
    # whole number of samples leaves a first coefficient ~1e-10 of the others, in a b ~1e-8). On the
    # numerator scaled to a largest coefficient of 1, with the scale put back on the first section,
    # every coefficient is kept and the product of the sections is (b, a) to rounding; a leading
    # coefficient below 1e-14 of the largest is rounding, and counts as one more sample of delay.
    scale = float(np.max(np.abs(b_rat))) if b_rat.size else 1.0
    while b_rat.size > 1 and abs(b_rat[0]) <= 1e-14 * scale:
        b_rat, d = b_rat[1:], d + 1
    n = max(b_rat.size, a_rat.size)
    b_rat = np.concatenate([b_rat, np.zeros(n - b_rat.size)])
    a_rat = np.concatenate([a_rat, np.zeros(n - a_rat.size)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BadCoefficients)
        if n > 1:
            rational = tf2sos(b_rat / scale, a_rat)
            rational[0, :3] *= scale
        else:
            rational = np.array([[b_rat[0], 0.0, 0.0, 1.0, 0.0, 0.0]])
    sections = [rational]
    sections += [np.array([[0.0, 0.0, 1.0, 1.0, 0.0, 0.0]])] * (d // 2)
    if d % 2:
        sections.append(np.array([[0.0, 1.0, 0.0, 1.0, 0.0, 0.0]]))
    return np.vstack(sections)


def write_filter(path, filt: DiscreteFilter, *, provenance: dict | None = None, force: bool = False,
                 position_unit: str = "m", force_unit: str = "N", model_chain: Chain | None = None) -> dict:
    """Write FILTER.json atomically (:func:`filter_dict`); return the object written."""
    d = filter_dict(filt, provenance=provenance, position_unit=position_unit, force_unit=force_unit,
                    model_chain=model_chain)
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


@dataclass(frozen=True)
class FilterFile:
    """A validated FILTER.json: the filter and the units it maps between (``force``, ``position``)."""

    filter: DiscreteFilter
    units: dict
    source: str


def load_filter_file(path) -> FilterFile:
    """:func:`load_filter` with the file's units (:func:`filter_units`)."""
    d = read_json(path, what="filter", max_bytes=MAX_FILTER_BYTES)
    return FilterFile(filter_from_dict(d, source=str(path)), filter_units(d, source=str(path)), str(path))


_BRACKETED = re.compile(r"^\s*(?:force|position)\s*\[([^\]]{1,32})\]\s*$")


def filter_units(d: dict, *, source: str = "filter") -> dict:
    """``{"force": F, "position": X}`` of a parsed FILTER.json: its ``units``; in a file without them,
    the units in brackets of ``input`` and ``output`` (``"force [A]"``); else N and m."""
    units = {"force": "N", "position": "m"}
    given = d.get("units")
    if given is not None:
        if not isinstance(given, dict):
            raise InputError(f"{source}: units must be an object {{force, position}}")
        for key in units:
            value = given.get(key, units[key])
            if not (isinstance(value, str) and 0 < len(value) <= 32 and value.isprintable()):
                raise InputError(f"{source}: units.{key} = {value!r:.40} must be a short printable string")
            units[key] = value
        return units
    for key, field_name in (("force", "input"), ("position", "output")):
        text = d.get(field_name)
        m = _BRACKETED.match(text) if isinstance(text, str) else None
        if m is not None:
            units[key] = m.group(1).strip()
    return units


def filter_from_dict(d, *, source: str = "filter") -> DiscreteFilter:
    """Validate a parsed FILTER.json object and build its :class:`~sysid.sampled.DiscreteFilter`."""
    if not isinstance(d, dict):
        raise InputError(f"{source}: expected a JSON object at the top level")
    if d.get("schema") != FILTER_SCHEMA:
        raise InputError(f"{source}: schema is {d.get('schema')!r}, expected {FILTER_SCHEMA!r}")
    version = d.get("schema_version")
    if isinstance(version, bool) or version != FILTER_SCHEMA_VERSION:
        raise InputError(f"{source}: schema_version {version!r} is not supported (expected {FILTER_SCHEMA_VERSION})")
    if "state_space" in d:
        raise InputError(f"{source}: is an N-axis filter (n_axes = {d.get('n_axes')!r}, a state_space); a one-axis "
                         "loop needs b and a (sysid.io.coupled_filter_file reads it)")
    for key in ("sample_rate_hz", "method", "prewarp_hz", "b", "a", "delay_s", "drive_pole_hz"):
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
        reduced = ReducedModel(vals["mass"], vals["damping"], vals["stiffness"])
    chain = _carried_chain(d, fs, source)
    if d["method"] == "zoh" and prewarp is not None:
        raise InputError(f"{source}: prewarp_hz = {prewarp!r} with method 'zoh'; a prewarp belongs to a Tustin filter")
    return DiscreteFilter(b, a, fs, method=d["method"], prewarp_hz=prewarp, reduced=reduced, chain=chain)


def _carried_chain(d: dict, fs_hz: float, source: str) -> Chain | None:
    """The device factors the filter carries (``delay_s``, ``drive_pole_hz``, ``drive_rolloff``,
    ``reduced.antiresonance``; null: none), None without any."""
    delay_s = _number(d["delay_s"], "delay_s", source)
    if not 0.0 <= delay_s < (MAX_ORDER + 1) / fs_hz:
        raise InputError(f"{source}: delay_s = {delay_s!r} must lie in [0, {(MAX_ORDER + 1) / fs_hz:g}) s "
                         f"({MAX_ORDER + 1} samples)")
    if d.get("drive_pole_hz") is not None:
        _number(d["drive_pole_hz"], "drive_pole_hz", source)
    reduced = d["reduced"] if isinstance(d.get("reduced"), dict) else {}
    keys = {DrivePole.KEY: d.get("drive_pole_hz"), DriveRolloff.KEY: d.get("drive_rolloff"),
            Antiresonance.KEY: reduced.get(Antiresonance.KEY)}
    try:
        factors = [Antiresonance.from_keys(keys, "reduced."), DrivePole.from_keys(keys), DriveRolloff.from_keys(keys)]
    except ParameterError as exc:
        raise InputError(f"{source}: {exc}") from None
    chain = Chain(tuple(f for f in factors if f is not None) + ((Delay(delay_s),) if delay_s > 0 else ()))
    return chain if chain.factors else None


def _positive(v, where: str, source: str) -> float:
    value = _number(v, where, source)
    if value <= 0:
        raise InputError(f"{source}: {where} = {value!r} must be positive")
    return value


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
    # The product of the sections with np.convolve, which keeps leading zeros (a delay), where
    # scipy.signal.sos2tf's np.polymul drops them.
    bs, as_ = np.array([1.0]), np.array([1.0])
    for row in rows:
        bs, as_ = np.convolve(bs, row[:3]), np.convolve(as_, row[3:])
    bs, as_ = np.trim_zeros(bs, "b"), np.trim_zeros(as_, "b")
    b, a = np.trim_zeros(b, "b"), np.trim_zeros(a, "b")
    n = max(len(bs), len(b), len(as_), len(a))
    pad = lambda c: np.concatenate([c, np.zeros(n - len(c))])  # noqa: E731
    scale = max(np.max(np.abs(b)), np.max(np.abs(a)))
    # sos and (b, a) are two roundings of one filter: they must agree to float precision.
    if not (np.allclose(pad(bs), pad(b), rtol=1e-9, atol=1e-12 * scale)
            and np.allclose(pad(as_), pad(a), rtol=1e-9, atol=1e-12)):
        raise InputError(f"{source}: sos does not describe the same filter as b and a")

