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
    tustin,
    tustin_response,
    zoh_filter,
    zoh_response,
)

__all__ = ["cancellation_filter", "measured_response"]

def measured_response(model: FullModel | ReducedModel, f_hz, fs_hz: float, *, chain: MeasurementChain,
                      output_kind: str = "position", intersample: str = "zoh",
                      method: str | None = None) -> np.ndarray:
    """The model as a log measures it through ``chain``, position-normalised like the ETFE [m/N].

    A reduced model whose filter is Tustin (``method``, default :func:`default_filter_method`) and
    whose sensor adds nothing but its gain is the Tustin filter it runs as; otherwise the exact
    sampled g e^{-s (tau + tau_s)} G(s) D(s) R(s) S(s) L(s) with the sensor's derivative
    (:func:`sysid.sampled.zoh_response`), divided by (j w)^n; for band-limited data the continuous chain.
    """
    f_hz = np.asarray(f_hz, dtype=float)
    method = default_filter_method(chain) if method is None else method
    plain = not chain.has_sensor_dynamics and chain.sensor_latency_s == 0
    if isinstance(model, ReducedModel) and method == "tustin" and plain:
        g = chain.polarity * chain.sensor_gain
        if intersample != "zoh":
            return g * model.response(f_hz)
        return g * tustin_response(*model.tf(), f_hz, fs_hz)
    num, den = chain.apply(*model.tf(), sensor=True)
    if intersample != "zoh":
        s = 2j * np.pi * f_hz
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * chain.measured_delay_s)
    order = {"position": 0, "velocity": 1, "acceleration": 2}[output_kind]
    return zoh_response(num, den, f_hz, fs_hz, delay_s=chain.measured_delay_s, output_order=order)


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
        The chain fitted with the model; the filter carries its device factors (delay, drive pole,
        roll-off), never the sensor's (gain, polarity, latency, high-pass, low-pass): they are the
        identification's sensor, not the loop's force path.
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
        if chain.has_drive_dynamics:
            raise ParameterError("the Tustin filter is the bare model; a model with a delay, a drive pole or a "
                                 "roll-off runs as the exact sampled chain (method 'zoh')")
        b, a = tustin(*reduced.tf(), fs_hz, prewarp_hz=prewarp_hz)
        check_stable(b, a, where="cancellation filter")
        return DiscreteFilter(b, a, fs_hz, method="tustin", prewarp_hz=prewarp_hz, reduced=reduced,
                              chain=MeasurementChain())
    if prewarp_hz is not None:
        raise ParameterError("prewarp_hz applies to the Tustin filter of a model without delay or drive pole; "
                             "this model's filter is the exact sampled chain (no prewarp)")
    num, den = chain.apply(*reduced.tf(), sensor=False)
    return zoh_filter(num, den, fs_hz, delay_s=delay_s, reduced=reduced, chain=chain.drive(include_delay=include_delay))
