"""The master models as a log sees them: zero-order-hold sampled, or the Tustin filter the cancellation runs."""

from __future__ import annotations

import numpy as np

from sysid.models import (
    FullModel,
    ReducedModel,
)
from sysid.sampled import tf_zoh_response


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
    """What the cancellation subtracts, per unit force [m/N]: for a device log ("zoh") the Tustin
    filter at the log's rate, x_hat[k] = lfilter(b, a, F)[k] (the filter export writes and the loop
    runs); for band-limited data ("bl") the continuous model."""
    if intersample != "zoh":
        return model.response(f_hz)
    from sysid.sampled import filter_response

    return filter_response(*cancellation_ba(model, fs_hz), f_hz, fs_hz)


def cancellation_ba(model: ReducedModel, rate_hz: float):
    """Tustin discretisation of Ghat at the loop rate (the filter export writes)."""
    import warnings

    from scipy.signal import BadCoefficients, bilinear

    num, den = model.tf()
    # bilinear() normalises by the denominator and flags numerator coefficients that are tiny
    # relative to it (1/(m s^2 + ...) at kHz rates gives ~1e-8): harmless here, the numerator is
    # exactly (1 + z^-1)^2 times a scale.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BadCoefficients)
        return bilinear(num, den, fs=rate_hz)


def tustin_reduced_response(model: ReducedModel, f_hz, fs_hz: float) -> np.ndarray:
    """The Tustin filter of Ghat at exp(jwT), evaluated directly [m/N].

    Notes
    -----
    The bilinear map s = 2 fs (z - 1)/(z + 1) sends z = e^{jwT} to s_w = j 2 fs tan(wT/2), so the
    filter's response is Ghat(s_w) = 1/(m s_w^2 + b s_w + k): the same numbers as
    ``filter_response(*cancellation_ba(model, fs), f, fs)`` (to rounding) without forming (b, a).
    """
    s = 2j * fs_hz * np.tan(np.pi * np.asarray(f_hz, dtype=float) / fs_hz)
    return 1.0 / ((model.mass * s + model.damping) * s + model.stiffness)

