"""The coupled cancellation filter of an N-axis master: the discrete MIMO G_hat(z) for the real-time loop.

The paper's filter (Eq. 5-7) predicts the motion the fed-back force induces on one axis; on a
coupled master the force on axis j moves axis i too, and the filter is the N x N system

    x_hat = G_hat(z) F_applied,   G_hat(s) = (M s^2 + B s + K)^-1 (:class:`sysid.coupled.CoupledModel`),

discretised exactly as the loop samples it: each input axis j's force held over a period, through
its device chain e^{-s tau_j} D_j(s) (the latency in whole and fractional ticks and the drive pole
of its :class:`~sysid.chain.Chain`, through ``delay_s`` and ``drive_tf()``), the
prediction of tick k read before the tick's force acts (:func:`sysid.state_space.delayed_zoh`; for
one axis the one-axis ZOH filter, :func:`sysid.sampled.zoh_filter`). It is a state-space system
(A, B, C, D = 0) at the loop rate: FILTER.json's ``state_space``
(:mod:`sysid.io.coupled_filter_file`), the C header's step (:mod:`sysid.io.coupled_c_header`).

* :func:`coupled_filter`: the filter of a coupled model with its chains;
* :func:`per_axis_filter`: its diagonal alone, N one-axis filters that ignore the coupling (each
  predicts its own axis's induced motion exactly as the coupled filter does, and nothing of the
  others'): the per-axis cancellation the coupled one is compared with;
* :func:`export_coupled_filter`: the filter ``teleid export`` writes of an N-axis MODEL.json, at the
  rate it chooses (and why);
* :func:`structural_model`: the coupled reduced model of a device's structural modes
  (:func:`sysid.cancellation.filter_design.reduced_from_truth` for N axes), and
  :func:`default_coupled_filter`, the filter a simulation of an N-axis testbed uses when none is given.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sysid.chain import Chain, Delay
from sysid.checks import check_rate
from sysid.coupled import CoupledModel
from sysid.coupled_testbed import CoupledTestbed
from sysid.errors import ParameterError
from sysid.io.model_file import CoupledModelFile
from sysid.state_space import StateSpaceFilter, delayed_zoh, diagonal_system, drive_augmented

__all__ = ["ExportedCoupledFilter", "coupled_filter", "default_coupled_filter", "export_coupled_filter",
           "per_axis_filter", "structural_model"]


def coupled_filter(model: CoupledModel, fs_hz: float, *, chains: Sequence[Chain] | None = None,
                   include_delay: bool = True) -> StateSpaceFilter:
    """The exact sampled coupled cancellation filter (module docstring) at the loop rate ``fs_hz``.

    Parameters
    ----------
    model : CoupledModel
        G_hat(s) = (M s^2 + B s + K)^-1, N axes.
    fs_hz : float
        The loop's rate [Hz].
    chains : sequence of N Chain, optional
        Each input axis's device chain (its ``delay_s`` and ``drive_tf()``: drive pole and roll-off;
        the sensor's factors are never the filter's). None: no chain on any axis.
    include_delay : bool
        Carry the chains' delays (False: a latency of the identification's sensor, which the loop's
        encoder does not have; as :func:`sysid.cancellation.filter_design.model_filter`).

    Returns
    -------
    StateSpaceFilter
        Inputs the N applied forces [N], outputs the N predicted motor positions [m]; ``chains`` what
        it carries.

    Examples
    --------
    >>> import numpy as np
    >>> from sysid.cancellation.coupled_filter import coupled_filter
    >>> from sysid.coupled import CoupledModel
    >>> g = CoupledModel(np.diag([0.1, 0.1]), np.diag([2.0, 2.0]), [[2e4, -5e3], [-5e3, 2e4]])
    >>> filt = coupled_filter(g, 5000.0)
    >>> filt.system.n_states, filt.n_axes
    (4, 2)
    >>> x = filt.lsim([[1.0, 0.0]] * 3)  # 1 N held on axis 0: axis 0 moves F t^2 / (2 m) at first
    >>> [round(float(v) * 1e6, 3) for v in x[:, 0]], bool(0 < x[2, 1] < 1e-3 * x[2, 0])  # um; axis 1 a little
    ([0.0, 0.2, 0.796], True)
    """
    if not isinstance(model, CoupledModel):
        raise ParameterError(f"coupled_filter needs a CoupledModel (got {type(model).__name__})")
    fs_hz = check_rate(fs_hz)
    n = model.n_axes
    chains = tuple(chains) if chains is not None else (Chain(),) * n
    if len(chains) != n:
        raise ParameterError(f"{len(chains)} chains for a {n}-axis model: give one per input axis")
    carried = tuple(c.drive(include_delay=include_delay) for c in chains)
    A, B, C, _ = model.state_space()
    Aa, Ba = drive_augmented(A, B, [c.drive_tf() for c in carried])
    Ca = np.hstack([C, np.zeros((n, Aa.shape[0] - A.shape[0]))])
    system = delayed_zoh(Aa, Ba, Ca, fs_hz, [c.delay_s for c in carried])
    return StateSpaceFilter(system, method="zoh", model=model, chains=carried)


def per_axis_filter(filt: StateSpaceFilter) -> StateSpaceFilter:
    """The filter's diagonal: N one-axis filters, input i to output i, the coupling left out.

    Notes
    -----
    :func:`sysid.state_space.diagonal_system`: its entry (i, i) is the coupled filter's G_hat_ii(z)
    exactly, its off-diagonal entries zero.
    """
    return StateSpaceFilter(diagonal_system(filt.system), method=filt.method, model=filt.model, chains=filt.chains)


def structural_model(device: CoupledModel, n_axes: int) -> CoupledModel:
    """The coupled reduced model of a device's ``n_axes`` highest modes, seen at its first ``n_axes``
    coordinates (the motors): what a perfect identification of the structural modes gives.

    Notes
    -----
    With the device's motor-to-motor response G(s) = sum over its pole pairs of R/(s - p) + conj,
    each structural pair contributes (N1 s + N0)/(s^2 + c s + w^2), N0 = -2 Re(R conj(p)),
    c = -2 Re p, w = |p|, N1 ~ 0 for light damping. Keeping those n_axes pairs, N0_k = psi_k psi_k^T
    (its leading eigenpair; exact for proportional damping), and with Psi = [psi_1 ... psi_n]

        G_hat(s) = Psi diag(1 / (s^2 + c_k s + w_k^2)) Psi^T = (M s^2 + B s + K)^-1,
        M = Psi^-T Psi^-1,  B = Psi^-T diag(c) Psi^-1,  K = Psi^-T diag(w^2) Psi^-1,

    symmetric positive definite. For one axis it is
    :func:`sysid.cancellation.filter_design.reduced_from_truth` (psi^2 = n0: m = 1/n0, b = c/n0,
    k = w^2/n0).
    """
    n = int(n_axes)
    if not 1 <= n <= device.n_axes:
        raise ParameterError(f"n_axes = {n_axes!r} must lie between 1 and the device's {device.n_axes} coordinates")
    A, B, C, _ = device.state_space()
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    upper = np.flatnonzero(lam.imag > 1e-9 * np.abs(lam))
    if upper.size < n:
        raise ParameterError(f"the device has {upper.size} underdamped modes; {n} are needed")
    keep = upper[np.argsort(np.abs(lam[upper]))[-n:]]
    psi, c, w2 = [], [], []
    for k in keep:
        R = np.outer(C[:n] @ V[:, k], W[k] @ B[:, :n])
        N0 = -2.0 * np.real(R * np.conj(lam[k]))
        vals, vecs = np.linalg.eigh(0.5 * (N0 + N0.T))
        psi.append(np.sqrt(max(vals[-1], 0.0)) * vecs[:, -1])
        c.append(-2.0 * lam[k].real)
        w2.append(abs(lam[k]) ** 2)
    P_inv = np.linalg.inv(np.column_stack(psi))
    M = P_inv.T @ P_inv
    return CoupledModel(M, P_inv.T @ np.diag(c) @ P_inv, P_inv.T @ np.diag(w2) @ P_inv)


def default_coupled_filter(testbed: CoupledTestbed) -> tuple[StateSpaceFilter, str]:
    """The coupled filter a simulation of ``testbed`` uses when the user gives none, and its description:
    the :func:`structural_model` of the true master through its true drive chains, at the loop rate."""
    model = structural_model(testbed.master_model(), testbed.n_axes)
    filt = coupled_filter(model, testbed.loop.rate_hz, chains=testbed.drive_chains())
    modes = ", ".join(f"{m.frequency_hz:.4g} Hz" for m in model.modes())
    return filt, f"default (no --filter): the testbed's true structural modes ({modes}), coupled, exact ZOH"


@dataclass(frozen=True)
class ExportedCoupledFilter:
    """The filter ``teleid export`` writes of an N-axis MODEL.json (:func:`export_coupled_filter`):
    the filter at the rate it runs at, and where that rate came from ("the loop rate given" or "the
    log's sample rate")."""

    filter: StateSpaceFilter
    rate_source: str


def export_coupled_filter(model: CoupledModelFile, *, loop_rate_hz: float | None = None,
                          include_delay: bool = True) -> ExportedCoupledFilter:
    """The coupled filter of an N-axis MODEL.json (``sysid.io.model_file.read_coupled_model``) for the
    real-time loop: its coupled model through each axis's fitted delay (the sensor's factors are never
    the filter's), at ``loop_rate_hz`` (default: the rate of the log it was fitted to)."""
    if loop_rate_hz is not None:
        rate_hz, source = check_rate(loop_rate_hz, "loop_rate_hz"), "the loop rate given"
    else:
        rate_hz, source = model.sample_rate_hz, "the log's sample rate"
    chains = [Chain((Delay(float(t)),) if t else ()) for t in model.delays_s]
    if not isinstance(model.model, CoupledModel):
        raise ParameterError(f"{model.source}: holds no coupled model")
    return ExportedCoupledFilter(coupled_filter(model.model, rate_hz, chains=chains, include_delay=include_delay),
                                 source)
