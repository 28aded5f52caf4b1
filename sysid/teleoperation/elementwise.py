"""The few operations a servo tick needs beyond arithmetic, on one run's floats and on a batch's arrays.

The controller law (:mod:`sysid.teleoperation.controller`) and the simulator's tick loop
(:mod:`sysid.teleoperation.simulate`) are each written once. Everything else they do -- ``+ - * /``,
``abs``, comparisons, ``&``, ``|`` and ``^`` of the comparisons' results -- means the same on a Python
float and, element by element, on a numpy array, so the same lines run one controller on floats
(a real-time loop, a single simulated run) and a batch of controllers on arrays (every gain and
compensator of a sweep in one pass), the way ``scipy.signal.lfilter`` treats one signal as a batch
of one. What does not carry over (a choice between two values, a clip, a rounding, a test of "any"
or "all") is one of the operations here, in two implementations that give the same bits:
:data:`FLOATS` on Python floats and bools, :data:`ARRAYS` on numpy arrays.

Per element, ``ARRAYS.f(x)[i] == FLOATS.f(x[i])`` bit for bit: numpy's elementwise arithmetic is
IEEE double precision rounded to nearest like Python's, both roundings are half to even, and the
clip picks the same one of its three values. The one exception is the sign of a zero: a value that
quantises to zero is +0.0 on floats (as Python's ``round`` gives it) and keeps its sign on arrays
(as ``np.round`` gives it); no comparison or sum can tell the two apart.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ARRAYS", "FLOATS", "Elementwise"]


def _float_where(condition, a, b):
    return a if condition else b


def _float_clip(x, limit):
    return limit if x > limit else (-limit if x < -limit else x)


# 1.5 * 2**52: adding it to |v| < 2**51 leaves a double whose last bit is worth 1, so the sum rounds v
# to the nearest integer, half to even, as round() and np.round do, and subtracting it back is exact.
_ROUNDING = 6755399441055744.0


_ROUNDING_RANGE = 2.0**51


def _float_quantize(x, step):
    if step <= 0:
        return x
    v = x / step
    if -_ROUNDING_RANGE < v < _ROUNDING_RANGE:
        return step * ((v + _ROUNDING) - _ROUNDING)
    return step * round(v) if abs(v) < math.inf else x  # already whole; infinities and NaN pass


def _array_clip(x, limit):
    return np.minimum(np.maximum(x, -limit), limit)  # np.clip's values, without its overhead


def _array_quantize(x, step):
    return x if step <= 0 else step * np.round(x / step)


def _array_any(x) -> bool:
    return bool(np.any(x))


def _array_all(x) -> bool:
    return bool(np.all(x))


@dataclass(frozen=True)
class Elementwise:
    """One number kind's implementations of the operations a tick needs beyond arithmetic.

    Attributes
    ----------
    where : (condition, a, b) -> a where condition else b
    clip : (x, limit) -> x clipped to [-limit, limit]
    quantize : (x, step) -> x rounded to the nearest multiple of ``step`` (half to even); a step
        <= 0 leaves x unchanged, as do infinities and NaN
    any, all : (condition) -> bool, over every element (a float's condition is its own)

    A condition's negation needs none: ``c ^ True`` is ``not c`` on a bool and on a bool array.
    """

    where: Callable[[Any, Any, Any], Any]
    clip: Callable[[Any, float], Any]
    quantize: Callable[[Any, float], Any]
    any: Callable[[Any], bool]
    all: Callable[[Any], bool]


FLOATS = Elementwise(where=_float_where, clip=_float_clip, quantize=_float_quantize, any=bool, all=bool)


ARRAYS = Elementwise(where=np.where, clip=_array_clip, quantize=_array_quantize, any=_array_any, all=_array_all)
