"""Input checks shared by every layer: one rule and one message for each kind of value.

Each check returns the value converted (a float, a pair of floats, a string) or raises on the first
problem, with a message that names the value and the limit it broke: ``f"{name} = {value!r} must be
..."``. A caller's option raises :class:`~sysid.errors.ParameterError` (the default); a reader checking
a file's content passes ``error=InputError`` and a ``name`` that starts with the file
(``"MODEL.json: reduced.band_hz"``), so the message says which file and which field.

Examples
--------
>>> from sysid.checks import check_band, check_rate
>>> check_rate(5000)
5000.0
>>> check_band((58.0, 207.0), 5000.0)
(58.0, 207.0)
>>> check_band((100.0, 3000.0), 5000.0)
Traceback (most recent call last):
...
sysid.errors.ParameterError: band_hz = (100, 3000) Hz: the upper edge is above Nyquist (2500 Hz)
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

from sysid.errors import ParameterError

__all__ = [
    "MAX_RATE_HZ",
    "OUTPUT_KINDS",
    "check_band",
    "check_choice",
    "check_number",
    "check_output_kind",
    "check_positive",
    "check_prewarp",
    "check_rate",
]

# Above this a sample rate is refused: the Tustin map's numerator (~1/(4 m fs^2)) loses its digits
# against the denominator, and no servo loop or log that teleid handles runs that fast.
MAX_RATE_HZ = 1e6


OUTPUT_KINDS = ("position", "velocity", "acceleration")


def check_number(value, name: str, *, error: type[Exception] = ParameterError) -> float:
    """A finite real number (a bool or a string is not one), as a float."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise error(f"{name} = {value!r} is not a number")
    v = float(value)
    if not math.isfinite(v):
        raise error(f"{name} = {value!r} is not finite")
    return v


def check_positive(value, name: str, *, error: type[Exception] = ParameterError) -> float:
    """A finite number above zero, as a float."""
    v = check_number(value, name, error=error)
    if v <= 0:
        raise error(f"{name} = {value!r} must be positive")
    return v


def check_rate(fs_hz, name: str = "fs_hz", *, error: type[Exception] = ParameterError) -> float:
    """A sample rate [Hz]: finite, positive, at most :data:`MAX_RATE_HZ`."""
    fs = check_positive(fs_hz, name, error=error)
    if fs > MAX_RATE_HZ:
        raise error(f"{name} = {fs_hz!r} exceeds {MAX_RATE_HZ:g} Hz")
    return fs


def check_band(band_hz, fs_hz: float, name: str = "band_hz", *,
               error: type[Exception] = ParameterError) -> tuple[float, float]:
    """A frequency band (lo, hi) [Hz] with 0 < lo < hi <= fs_hz/2, as two floats.

    The one rule for every band: the fits' (their log-frequency weights and grids need lo > 0), the
    verification's, and the bands a MODEL.json records.
    """
    try:
        lo_value, hi_value = band_hz
    except (TypeError, ValueError):
        raise error(f"{name} = {band_hz!r} must be a pair (lo, hi) in Hz") from None
    lo = check_number(lo_value, f"{name}[0]", error=error)
    hi = check_number(hi_value, f"{name}[1]", error=error)
    shown = f"{name} = ({lo:g}, {hi:g}) Hz"
    nyquist = fs_hz / 2
    if lo <= 0:
        raise error(f"{shown}: the lower edge must be positive")
    if hi <= lo:
        raise error(f"{shown} is empty: the upper edge must exceed the lower")
    if hi > nyquist:
        raise error(f"{shown}: the upper edge is above Nyquist ({nyquist:g} Hz)")
    return lo, hi


def check_prewarp(prewarp_hz, fs_hz: float, name: str = "prewarp_hz", *,
                  error: type[Exception] = ParameterError) -> float | None:
    """A Tustin prewarp frequency [Hz] strictly between 0 and Nyquist, or None (no prewarp)."""
    if prewarp_hz is None:
        return None
    f = check_positive(prewarp_hz, name, error=error)
    if f >= fs_hz / 2:
        raise error(f"{name} = {prewarp_hz!r} must be below Nyquist ({fs_hz / 2:g} Hz at {fs_hz:g} Hz)")
    return f


def check_choice(value, choices: Sequence, name: str, *, error: type[Exception] = ParameterError):
    """One of ``choices`` (a bool never passes for the number 1 or 0)."""
    if isinstance(value, bool) or value not in choices or not any(type(value) is type(c) for c in choices):
        raise error(f"{name} = {value!r} is not one of {', '.join(str(c) for c in choices)}")
    return value


def check_output_kind(kind, name: str = "output_kind", *, error: type[Exception] = ParameterError) -> str:
    """What a log's output measures: one of :data:`OUTPUT_KINDS`."""
    return check_choice(kind, OUTPUT_KINDS, name, error=error)
