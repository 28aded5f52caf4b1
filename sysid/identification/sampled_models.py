"""The master models as a log sees them: zero-order-hold sampled, or the Tustin filter the cancellation runs."""

from __future__ import annotations

import numpy as np

from sysid.checks import check_positive
from sysid.errors import ParameterError
from sysid.models import (
    FullModel,
    MeasurementChain,
    ReducedModel,
)
from sysid.sampled import (
    CANCELLATION_METHODS,
    DiscreteFilter,
    check_stable,
    default_filter_method,
    filter_response,
    tf_zoh_response,
    tustin,
    zoh_filter,
    zoh_response,
)

__all__ = ["cancellation_filter", "cancellation_response", "full_response", "measured_response", "reduced_response"]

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
    by 1e-6 relative with the last bits of its residuals (a real closed-loop axis of ~100 kg: 99.5393 kg or 99.5392 kg).
    """
    if intersample != "zoh":
        return model.response(f_hz)
    return filter_response(*tustin(*model.tf(), fs_hz), f_hz, fs_hz)


def measured_response(model: FullModel | ReducedModel, f_hz, fs_hz: float, *, chain: MeasurementChain,
                      output_kind: str = "position", intersample: str = "zoh",
                      method: str | None = None) -> np.ndarray:
    """The model as a log measures it through ``chain``, position-normalised like the ETFE [m/N].

    A reduced model whose filter is Tustin (``method``, default :func:`default_filter_method`) and
    whose sensor has no high-pass or low-pass is the Tustin filter it runs as
    (:func:`cancellation_response`); otherwise the exact sampled e^{-s tau} G(s) D(s) S(s) L(s) with
    the sensor's derivative
    (:func:`sysid.sampled.zoh_response`), divided by (j w)^n; for band-limited data the continuous
    chain.
    """
    f_hz = np.asarray(f_hz, dtype=float)
    method = default_filter_method(chain) if method is None else method
    if isinstance(model, ReducedModel) and method == "tustin" and not chain.has_sensor_dynamics:
        return cancellation_response(model, f_hz, fs_hz, intersample=intersample)
    num, den = chain.apply(*model.tf(), sensor=True)
    if intersample != "zoh":
        s = 2j * np.pi * f_hz
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * chain.delay_s)
    order = {"position": 0, "velocity": 1, "acceleration": 2}[output_kind]
    return zoh_response(num, den, f_hz, fs_hz, delay_s=chain.delay_s, output_order=order)


def cancellation_filter(reduced: ReducedModel, fs_hz: float, *, chain: MeasurementChain | None = None,
                        prewarp_hz: float | None = None, include_delay: bool = True,
                        method: str | None = None) -> DiscreteFilter:
    """The cancellation filter Ghat(z) the loop runs at ``fs_hz``: the one discretisation shared by
    the reduced fit, ``teleid export``, ``teleid verify`` and the loop tuning.

    Parameters
    ----------
    reduced : ReducedModel
        Ghat(s) = 1/(m s^2 + b s + k); every parameter positive.
    fs_hz : float
        The loop rate [Hz].
    chain : MeasurementChain, optional
        The delay and drive pole fitted with the model (the sensor's high-pass is never part of the
        filter: it is in the identification's sensor, not in the loop's force path).
    prewarp_hz : float, optional
        Tustin prewarp [Hz]; only for a model without delay and drive pole.
    include_delay : bool
        Carry the chain's delay (a drive or loop latency the real-time loop also has); False drops it
        (a latency of the identification's own sensor); the method stays the one of the chain.
    method : {"tustin", "zoh"}, optional
        The discretisation the fit compared the data with (``ReducedFit.filter_method``); default
        :func:`default_filter_method` of ``chain``. "tustin" needs a chain without delay and pole.

    Returns
    -------
    DiscreteFilter
        "tustin": the Tustin map of Eq. 7 (three coefficients each, paper Sec. 6). "zoh": the exact
        zero-order-hold discretisation of
        e^{-s tau} Ghat(s) D(s) with the force held over each tick and the prediction read before
        the tick's force acts (:func:`sysid.sampled.zoh_filter`, ``method="zoh"``): the whole
        samples of tau are leading zeros of ``b``, the fractional part is in its other
        coefficients, so (b, a) keep ``scipy.signal.lfilter``'s convention and the C header runs it
        unchanged.

    Examples
    --------
    >>> from sysid.identification.sampled_models import cancellation_filter
    >>> from sysid.models import MeasurementChain, ReducedModel
    >>> m = ReducedModel(0.12, 5.4, 24_500.0)
    >>> cancellation_filter(m, 5000.0).method, cancellation_filter(m, 5000.0).order
    ('tustin', 2)
    >>> filt = cancellation_filter(m, 5000.0, chain=MeasurementChain(delay_s=1.2e-3, drive_pole_hz=400.0))
    >>> filt.method, filt.order, int((filt.b == 0).sum())  # 6 whole samples: z^-7 times 3 coefficients
    ('zoh', 9, 7)
    >>> cancellation_filter(m, 5000.0, method="zoh").method  # the bare model as a sampled chain fitted it
    'zoh'
    """
    for name, value in reduced.parameters().items():
        check_positive(value, f"reduced model {name}")
    chain = MeasurementChain() if chain is None else chain
    method = default_filter_method(chain) if method is None else method
    if method not in CANCELLATION_METHODS:
        raise ParameterError(f"filter method {method!r}: expected one of {', '.join(CANCELLATION_METHODS)}")
    delay_s = chain.delay_s if include_delay else 0.0
    if method == "tustin":
        if chain.delay_s != 0.0 or chain.drive_pole_hz is not None:
            raise ParameterError("the Tustin filter is the bare 1/(m s^2 + b s + k); a model with a delay or a "
                                 "drive pole runs as the exact sampled chain (method 'zoh')")
        b, a = tustin(*reduced.tf(), fs_hz, prewarp_hz=prewarp_hz)
        check_stable(b, a, where="cancellation filter")
        return DiscreteFilter(b, a, fs_hz, method="tustin", prewarp_hz=prewarp_hz, reduced=reduced)
    if prewarp_hz is not None:
        raise ParameterError("prewarp_hz applies to the Tustin filter of a model without delay or drive pole; "
                             "this model's filter is the exact sampled chain (no prewarp)")
    num, den = chain.apply(*reduced.tf(), sensor=False)
    return zoh_filter(num, den, fs_hz, delay_s=delay_s, reduced=reduced)
