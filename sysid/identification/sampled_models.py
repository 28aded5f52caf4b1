"""The master models as a log sees them: zero-order-hold sampled, or the Tustin filter the cancellation runs."""

from __future__ import annotations

import numpy as np

from sysid.models import (
    FullModel,
    ReducedModel,
)
from sysid.sampled import filter_response, tf_zoh_response, tustin

__all__ = ["cancellation_response", "full_response", "reduced_response"]


def full_response(model: FullModel, f_hz, fs_hz: float, delay_s: float = 0.0, *,
                  intersample: str = "zoh") -> np.ndarray:
    """ZOH-sampled (or, for ``intersample="bl"``, continuous) response of the full model [m/N],
    optionally delayed by ``delay_s``."""
    f_hz = np.asarray(f_hz, dtype=float)
    num, den = model.tf()
    G = tf_zoh_response(num, den, f_hz, fs_hz) if intersample == "zoh" else model.response(f_hz)
    return G * np.exp(-2j * np.pi * f_hz * delay_s)


def reduced_response(model: ReducedModel, f_hz, fs_hz: float, *, intersample: str = "zoh") -> np.ndarray:
    """ZOH-sampled (or continuous, "bl") response of 1/(m s^2 + b s + k) [m/N], as the ETFE."""
    if intersample != "zoh":
        return model.response(f_hz)
    num, den = model.tf()
    return tf_zoh_response(num, den, f_hz, fs_hz)


def cancellation_response(model: ReducedModel, f_hz, fs_hz: float, *, intersample: str = "zoh") -> np.ndarray:
    """What the cancellation subtracts, per unit force [m/N]: for a device log ("zoh") the response
    of the Tustin filter's coefficients at the log's rate, x_hat[k] = lfilter(b, a, F)[k] (the filter
    export writes and the loop runs); for band-limited data ("bl") the continuous model.

    :func:`sysid.sampled.tustin_response` gives the same numbers to rounding from the map itself; the
    fit without a full model keeps this form because its least squares (default tolerances) moves
    by 1e-6 relative with the last bits of its residuals (EMPS: 99.5393 kg or 99.5392 kg).
    """
    if intersample != "zoh":
        return model.response(f_hz)
    return filter_response(*tustin(*model.tf(), fs_hz), f_hz, fs_hz)
