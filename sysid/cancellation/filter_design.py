"""Discretising the cancellation model for the servo loop (paper Sec. 6: "a Tustin approximation").

Every filter here is :meth:`sysid.chain.Chain.filter`'s, the one
discretisation the fits, ``teleid export``, ``teleid verify`` and the loop analysis share:

* :func:`discretize_reduced`: a bare reduced model Ghat(s) = 1/(m s^2 + b s + k) (Eq. 7), Tustin;
* :func:`model_filter`: the reduced model of a MODEL.json with the measurement chain fitted with
  it (Tustin without delay and drive pole; otherwise the exact zero-order-hold discretisation of
  e^{-s tau} Ghat(s) D(s), whose delay is whole samples of leading zeros of b and a fraction in its
  other coefficients), at any rate: the continuous model is re-discretised and the delay
  re-expressed at that rate;
* :func:`export_filter`: the filter ``teleid export`` writes, at the rate it chooses (and why).

Poles are checked by :func:`sysid.sampled.check_stable` before a filter is written or loaded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.chain import Chain, DrivePole
from sysid.checks import check_rate
from sysid.errors import InputError, ParameterError
from sysid.io.model_file import ModelFile
from sysid.models import ReducedModel
from sysid.sampled import DiscreteFilter, tustin

__all__ = ["NO_PREWARP", "ExportedFilter", "default_cancellation_filter", "discretize_reduced", "export_filter",
           "model_filter", "prewarp_for", "reduced_from_truth", "tustin_ba"]


def discretize_reduced(
    reduced: ReducedModel, fs_hz: float, *, prewarp_hz: float | None = None
) -> DiscreteFilter:
    """The cancellation filter Ghat(z): Tustin discretisation of Eq. 7 at the loop rate.

    Parameters
    ----------
    reduced : ReducedModel
        Ghat_f(s) = 1/(m s^2 + b s + k); every parameter must be finite and positive.
    fs_hz : float
        The servo loop rate [Hz].
    prewarp_hz : float, optional
        See :func:`sysid.sampled.tustin`.

    Returns
    -------
    DiscreteFilter
        Second order: b and a have three coefficients each, its poles inside the unit circle;
        ``reduced`` is the model given.

    Raises
    ------
    ParameterError
        A non-positive or non-finite parameter, a bad rate or prewarp frequency, or an unstable
        result.
    """
    return Chain().filter(reduced, fs_hz, prewarp_hz=prewarp_hz)


def model_filter(model: ModelFile, fs_hz: float, *, prewarp_hz: float | None = None,
                 include_delay: bool = True) -> DiscreteFilter:
    """The cancellation filter of a MODEL.json's reduced model with its measurement chain, at ``fs_hz``.

    Parameters
    ----------
    model : ModelFile
        Its ``reduced`` model and ``reduced_chain`` (delay tau, drive pole p; the sensor's high-pass
        is never part of the filter: it is in the identification's sensor, not in the loop).
    fs_hz : float
        The loop rate [Hz]; any rate (the continuous model is discretised there).
    prewarp_hz : float, optional
        Tustin prewarp [Hz]; only for a filter without delay and drive pole. Default
        (:func:`prewarp_for`): the one a tuned model was tuned with, else at the resonance of a model
        fitted to a band-limited log (:meth:`sysid.chain.Chain.default_prewarp_hz`); :data:`NO_PREWARP`
        for none.
    include_delay : bool
        Carry the fitted delay (a drive or loop latency the real-time loop also has); False leaves it
        out (a latency of the identification's own sensor, which the loop's encoder does not have).

    Returns
    -------
    DiscreteFilter
        ``chain`` is what the filter carries: the fitted drive pole, and the fitted delay unless
        ``include_delay`` is False.

    Notes
    -----
    The method is the model's ``reduced_filter_method``, the one its fit compared with the data, also
    when the delay is left out. Tustin: s = 2 fs (z - 1)/(z + 1) (paper Sec. 6). Otherwise the exact
    ZOH discretisation of e^{-s tau} Ghat(s) D(s), D(s) = 1/(1 + s/(2 pi p)), with tau = (d + phi) T
    at this rate: b = [0] * (d + 1) + [the fraction phi's coefficients] (:func:`sysid.sampled.zoh_filter`).

    Examples
    --------
    >>> from sysid.cancellation.filter_design import model_filter
    >>> from sysid.io.model_file import model_dict, model_from_dict
    >>> from sysid.chain import Chain, Delay, DrivePole
    >>> from sysid.models import ReducedModel
    >>> chain = Chain((Delay(1.2e-3), DrivePole(400.0)))
    >>> mf = model_from_dict(model_dict(None, ReducedModel(0.2, 5.0, 4e4), sample_rate_hz=40_000.0,
    ...                                 reduced_chain=chain))
    >>> [int((model_filter(mf, fs).b == 0).sum()) for fs in (40_000.0, 5_000.0)]  # 48 and 6 samples late
    [49, 7]
    >>> model_filter(mf, 5000.0, include_delay=False).delay_s
    0.0
    """
    if model.reduced is None:
        raise InputError(f"{model.source}: holds no reduced model (section 'reduced' is null); "
                         "refit with --model reduced or both")
    fs_hz = check_rate(fs_hz)
    return model.reduced_chain.filter(model.reduced, fs_hz, prewarp_hz=prewarp_for(model, fs_hz, prewarp_hz),
                                      include_delay=include_delay, method=model.reduced_filter_method)


NO_PREWARP = 0.0  # the prewarp_hz that asks for the Tustin map without prewarp (teleid export --prewarp-hz 0)


def prewarp_for(model: ModelFile, fs_hz: float, prewarp_hz: float | None) -> float | None:
    """The prewarp [Hz] of ``model``'s filter at ``fs_hz`` (None: none): ``prewarp_hz`` when given
    (:data:`NO_PREWARP`: none), else the tuning's for a model tuned for a loop, else the chain's
    default for the log the model was fitted to."""
    if prewarp_hz is not None:
        return None if prewarp_hz == NO_PREWARP else prewarp_hz
    if model.tuned_for_loop or model.reduced is None:
        return model.tuned_prewarp_hz
    return model.reduced_chain.default_prewarp_hz(model.reduced, fs_hz, model.intersample)


@dataclass(frozen=True)
class ExportedFilter:
    """The filter ``teleid export`` writes (:func:`export_filter`).

    Attributes
    ----------
    filter : DiscreteFilter
        The cancellation filter at the rate it runs at (``filter.sample_rate_hz``).
    rate_source : str
        Where that rate came from: "the loop rate given", "the loop it was tuned for" or "the log's
        sample rate".
    warnings : tuple of str
        What the user must know about this filter: a rate or a prewarp other than the ones a model
        tuned for a loop (``teleid fit --loop``) was checked at.
    """

    filter: DiscreteFilter
    rate_source: str
    warnings: tuple[str, ...] = ()


def export_filter(model: ModelFile, *, loop_rate_hz: float | None = None, prewarp_hz: float | None = None,
                  include_delay: bool = True) -> ExportedFilter:
    """The cancellation filter of a MODEL.json for the real-time loop, at the rate chosen here.

    Parameters
    ----------
    model : ModelFile
        Its reduced model, with the chain and the filter method its fit compared with the data.
    loop_rate_hz : float, optional
        The loop's rate [Hz]. Default: the loop's when the reduced model was tuned for one
        (``teleid fit --loop``), else the sample rate of the log it was fitted to (the rate the fit
        validated the filter at).
    prewarp_hz : float, optional
        Tustin prewarp [Hz]; refused for a model fitted as the exact sampled chain.
    include_delay : bool
        As :func:`model_filter`.

    Returns
    -------
    ExportedFilter

    Raises
    ------
    InputError
        The model has no reduced model.
    ParameterError
        A bad rate, or a prewarp for a model whose filter is the exact sampled chain.
    """
    if loop_rate_hz is not None:
        rate_hz, source = check_rate(loop_rate_hz, "loop_rate_hz"), "the loop rate given"
    elif model.tuned_for_loop and model.loop is not None:
        rate_hz, source = model.loop.rate_hz, "the loop it was tuned for"
    else:
        rate_hz, source = model.sample_rate_hz, "the log's sample rate"
    if prewarp_hz not in (None, NO_PREWARP) and model.reduced_filter_method != "tustin":
        raise ParameterError(f"--prewarp-hz {prewarp_hz:g}: {model.source}'s reduced model was fitted as the exact "
                             "sampled chain (a delay or a drive pole; filter_method 'zoh'), which has no prewarp")
    filt = model_filter(model, rate_hz, prewarp_hz=prewarp_hz, include_delay=include_delay)
    return ExportedFilter(filt, source, _tuning_warnings(model, filt))


def _tuning_warnings(model: ModelFile, filt: DiscreteFilter) -> tuple[str, ...]:
    """A filter of a model tuned for a loop at another prewarp or rate than the tuning checked."""
    if not model.tuned_for_loop:
        return ()

    def prewarp(hz):
        return "without prewarp" if hz is None else f"prewarped at {hz:g} Hz"

    out = []
    if model.tuned_prewarp_hz != filt.prewarp_hz:
        option = "no --prewarp-hz" if model.tuned_prewarp_hz is None else f"--prewarp-hz {model.tuned_prewarp_hz:g}"
        out.append(f"{model.source} was tuned (fit --loop) for a Tustin filter {prewarp(model.tuned_prewarp_hz)}; "
                   f"this one is {prewarp(filt.prewarp_hz)}, a filter whose stability the tuning did not check "
                   f"(export with {option})")
    rate = filt.sample_rate_hz
    if model.loop is not None and abs(rate - model.loop.rate_hz) > 1e-9 * rate:
        out.append(f"{model.source} was tuned (fit --loop) for a loop at {model.loop.rate_hz:g} Hz; this filter "
                   f"runs at {rate:g} Hz, a filter whose stability the tuning did not check")
    return tuple(out)


def reduced_from_truth(master) -> ReducedModel:
    """The structural mode of the true Gf as a reduced model (the default cancellation model).

    Notes
    -----
    Gf(s) = sum over the two pole pairs of r/(s - p) + conj; the structural pair's term is
    (n1 s + n0)/(s^2 + c1 s + w^2) with n1 ~ 0 for light damping, so G_hat = 1/(m s^2 + b s + k)
    with m = 1/n0, b = c1/n0, k = w^2/n0 (paper Eq. 7: the mode the cancellation must capture).
    """
    from scipy.signal import residue

    num, den = master.tf()
    r, p, _ = residue(num, den)
    i = int(np.argmax(np.abs(p) * (p.imag > 0)))
    pi, ri = p[i], r[i]
    n0 = -2.0 * (ri * np.conj(pi)).real
    w2, c1 = abs(pi) ** 2, -2.0 * pi.real
    return ReducedModel(mass=float(1 / n0), damping=float(c1 / n0), stiffness=float(w2 / n0))


def tustin_ba(model, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the Tustin discretisation of a model's tf() (the reduced G_hat = 1/(m s^2 + b s + k) as
    ``teleid export`` writes it, or any other model with ``tf()``): :func:`sysid.sampled.tustin`."""
    num, den = model.tf()
    return tustin(num, den, fs_hz)


def default_cancellation_filter(testbed) -> tuple[tuple, str]:
    """The cancellation filter a simulation uses when the user gives none: ``((b, a), description)``.

    :func:`reduced_from_truth` of the testbed's true master at the loop rate, as a perfect
    identification of the structural mode would export it: the Tustin map, or, when the testbed
    drives its master through a latency or a drive pole (:meth:`sysid.testbed.Testbed.drive_chain`),
    the exact sampled chain :meth:`sysid.chain.Chain.filter` makes.
    """
    red = reduced_from_truth(testbed.master_model())
    chain = testbed.drive_chain()
    params = f"m={red.mass:.4g} kg, b={red.damping:.4g} N s/m, k={red.stiffness:.4g} N/m"
    if chain.filter_method == "tustin":
        desc = f"default (no --filter): Tustin of the testbed's true structural mode, {params}"
        return tustin_ba(red, testbed.loop.rate_hz), desc
    filt = chain.filter(red, testbed.loop.rate_hz)
    pole = chain.get(DrivePole)
    return filt.ba, (f"default (no --filter): the testbed's true structural mode through its drive chain (delay "
                     f"{chain.delay_s * 1e3:.4g} ms, drive pole {'none' if pole is None else f'{pole.values()[0]:g}'} "
                     f"Hz), ZOH, {params}")
