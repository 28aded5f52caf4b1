"""The bundled master held by a hand, logging its motor encoder (:func:`simulate_master`).

The parameters are a :class:`sysid.testbed.Testbed`. State [xm, vm, xh, vh]; inputs: motor force Ff
(held constant over each servo period, as a DAC does) and the hand's anchor xu (the user's slow
voluntary drift), see :meth:`FullModel.state_space`.

* Linear case (no Coulomb friction, no backlash): the state is advanced with the exact zero-order-hold
  discretisation x[k+1] = Ad x[k] + Bd u[k], Ad = expm(A T), Bd = int_0^T expm(A t) dt B, computed
  from one matrix exponential of the augmented matrix [[A, B], [0, 0]] T. The recursion runs in modal
  coordinates (Ad diagonalised; the modes are distinct), one first-order recursion per mode via
  ``scipy.signal.lfilter``: exact, vectorised, and fast enough for hour-long records.
* Nonlinear case (friction and/or backlash): fixed-step classical Runge-Kutta (RK4) with
  ``substeps`` steps per servo period, the inputs held over the period. Coulomb friction is
  regularised as Fc tanh(vm / v_eps) with v_eps = 1e-4 m/s (a stiff but smooth stand-in for sign(vm),
  resolved by the 50 kHz default substep); backlash is a dead zone of total width ``backlash`` in the
  transmission spring (the damper acts throughout, a simplification).

Non-idealities applied in both cases: force quantisation to the DAC step before the motor, additive
white actuator noise, encoder quantisation of the recorded position (round to the nearest count).

The exact modal recursion (:class:`ModalChain`, :func:`run_modal`) is shared with the measurement
chain of :mod:`sysid.simulated_rig._chain`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sysid.errors import ParameterError
from sysid.models import FullModel, ReducedModel
from sysid.sampled import zoh_matrices
from sysid.testbed import Testbed

__all__ = ["ModalChain", "drift_signal", "modal_form", "quantize", "run_modal", "simulate_master", "simulate_nonlinear"]


def drift_signal(n: int, fs_hz: float, rms_m: float, rng: np.random.Generator | None) -> np.ndarray:
    """Slow voluntary motion: white noise through a 2nd-order Butterworth low-pass at 0.5 Hz, scaled
    to ``rms_m`` (so its content lies below 1 Hz); zeros when ``rms_m`` is zero (``rng`` unused)."""
    if rms_m == 0 or n == 0:
        return np.zeros(n)
    if rng is None:
        raise ParameterError(f"drift_signal needs an rng for {rms_m=} m of drift")
    from scipy.signal import butter, sosfilt

    sos = butter(2, 0.5, fs=fs_hz, output="sos")
    # Let the filter settle by running it over a lead-in of 4 s that is discarded.
    lead = int(4 * fs_hz)
    w = sosfilt(sos, rng.standard_normal(n + lead))[lead:]
    w -= w.mean()
    std = w.std()
    return w * (rms_m / std) if std > 0 else w


def quantize(x: np.ndarray, step: float) -> np.ndarray:
    return x if step <= 0 else step * np.round(x / step)


def simulate_master(
    testbed: Testbed,
    force_n: np.ndarray,
    fs_hz: float,
    *,
    rng: np.random.Generator | None = None,
    substeps: int = 10,
) -> np.ndarray:
    """Play force sequences on the simulated master held by the hand; return encoder positions.

    Parameters
    ----------
    testbed : Testbed
    force_n : array, shape (n,) or (n_trials, n)
        Force commands [N], sample k held over [k T, (k+1) T).
    fs_hz : float
        Servo rate; T = 1/fs_hz.
    rng : numpy Generator
        Source of actuator noise and hand drift (required when the testbed has either).
    substeps : int
        RK4 steps per servo period in the nonlinear case.

    Returns
    -------
    position_m : array of the shape of ``force_n``
        The motor encoder reading xm(k T), sampled at the start of each period (before force k acts),
        quantised to the encoder resolution. The master starts at rest at xm = xh = 0.
    """
    force = np.atleast_2d(np.asarray(force_n, dtype=float))
    n_trials, n = force.shape
    m = testbed.master
    dt = 1.0 / fs_hz
    noisy = m.actuator_noise > 0 or testbed.user.drift > 0
    if noisy and rng is None:
        raise ParameterError("simulate_master needs an rng for actuator noise and drift")

    applied = quantize(force, m.force_resolution)
    applied = np.clip(applied, -m.force_limit, m.force_limit)
    if m.actuator_noise > 0 and rng is not None:
        applied = applied + m.actuator_noise * rng.standard_normal(applied.shape)
    xu = np.stack([drift_signal(n, fs_hz, testbed.user.drift, rng) for _ in range(n_trials)])
    vu = np.gradient(xu, dt, axis=1) if n > 1 else np.zeros_like(xu)

    model = testbed.master_model()
    if m.coulomb_friction == 0 and m.backlash == 0:
        xm = _simulate_linear(model, applied, xu, vu, dt)
    elif isinstance(model, FullModel):
        xm = simulate_nonlinear(model, m.coulomb_friction, m.backlash, applied, xu, vu, dt, substeps)
    else:
        raise ParameterError("friction and backlash live in the two-mass master's transmission and motor: a rigid "
                             f"master (testbed {testbed.name!r}) has neither")
    xm = quantize(xm, m.encoder_resolution)
    return xm.reshape(np.shape(force_n))


def _simulate_linear(model: FullModel | ReducedModel, F, xu, vu, dt) -> np.ndarray:
    """Exact ZOH recursion in modal coordinates (see the module docstring)."""
    A, B, C, _ = model.state_space()
    Ad, Bd = zoh_matrices(A, B, dt)
    modal = modal_form(Ad, Bd, C, np.zeros((1, B.shape[1])), lag=0)
    return np.stack([run_modal(modal, (F[t], xu[t], vu[t])) for t in range(F.shape[0])])


@dataclass(frozen=True)
class ModalChain:
    """y[k] = Re sum_i left_i z_i[k - lag] + direct . u[k - lag], z_i[k+1] = lam_i z_i[k] + right_i . u[k]."""

    lam: np.ndarray  # (n,) eigenvalues of Ad
    left: np.ndarray  # (n,) output row in modal coordinates
    right: np.ndarray  # (n, m) modal input matrix
    direct: np.ndarray  # (m,) feedthrough
    lag: int  # output delay in samples


def modal_form(Ad, Bd, Cd, Dd, *, lag: int) -> ModalChain:
    lam, V = np.linalg.eig(Ad)
    return ModalChain(lam, (Cd @ V).ravel(), np.linalg.solve(V, Bd), np.asarray(Dd, float).ravel(), lag)


def run_modal(modal: ModalChain, inputs, chunk: int = 1 << 16) -> np.ndarray:
    """One trial through the modal recursion; ``inputs`` is a sequence of m equal-length rows.

    Runs in chunks of ``chunk`` samples, carrying each mode's state across chunks, so memory stays
    small for hour-long records.
    """
    from scipy.signal import lfilter

    n = len(inputs[0])
    out = np.zeros(n)
    z_state = np.zeros(modal.lam.size, dtype=complex)
    feedthrough = bool(np.any(modal.direct))
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        u = np.stack([row[start:stop] for row in inputs])
        drive = modal.right @ u  # (n_modes, m): modal input at each sample
        acc = np.zeros(stop - start)
        if feedthrough:
            acc += modal.direct @ u
        for i in range(modal.lam.size):
            # z_i[k+1] = lam_i z_i[k] + drive_i[k]: output z_i[k] is lfilter([0, 1], [1, -lam_i]).
            z, zf = lfilter([0.0, 1.0], [1.0, -modal.lam[i]], drive[i], zi=[z_state[i]])
            z_state[i] = zf[0]
            acc += (modal.left[i] * z).real
        out[start:stop] = acc
    if modal.lag:
        out = np.concatenate([np.zeros(min(modal.lag, n)), out[: max(n - modal.lag, 0)]])
    return out


def simulate_nonlinear(model: FullModel, fc, backlash, F, xu, vu, dt, substeps) -> np.ndarray:
    """Fixed-step RK4 with friction and backlash; inputs held over each servo period.

    The state is four scalars, so the loop runs on Python floats (far faster than numpy on
    4-element arrays); trials are independent and run one after another.
    """
    mm, mh, km, bm, ku, bu = (float(v) for v in model.vector())
    g = backlash / 2.0
    inv_v_eps = 1.0 / 1e-4
    h = dt / substeps
    h2, h6 = 0.5 * h, h / 6.0
    tanh = math.tanh

    def accel(xm, vm, xh, vh, f, xu_k, vu_k):
        d = xm - xh
        if d > g:
            d -= g
        elif d < -g:
            d += g
        else:
            d = 0.0
        f_tr = km * d + bm * (vm - vh)
        f_m = f - f_tr - (fc * tanh(vm * inv_v_eps) if fc else 0.0)
        return f_m / mm, (f_tr - ku * (xh - xu_k) - bu * (vh - vu_k)) / mh

    n_trials, n = F.shape
    out = np.empty((n_trials, n))
    for trial in range(n_trials):
        xm = vm = xh = vh = 0.0
        Fs, XU, VU = F[trial].tolist(), xu[trial].tolist(), vu[trial].tolist()
        row = [0.0] * n
        for k in range(n):
            row[k] = xm
            f, a, b = Fs[k], XU[k], VU[k]
            for _ in range(substeps):
                am1, ah1 = accel(xm, vm, xh, vh, f, a, b)
                vm2, vh2 = vm + h2 * am1, vh + h2 * ah1
                am2, ah2 = accel(xm + h2 * vm, vm2, xh + h2 * vh, vh2, f, a, b)
                vm3, vh3 = vm + h2 * am2, vh + h2 * ah2
                am3, ah3 = accel(xm + h2 * vm2, vm3, xh + h2 * vh2, vh3, f, a, b)
                vm4, vh4 = vm + h * am3, vh + h * ah3
                am4, ah4 = accel(xm + h * vm3, vm4, xh + h * vh3, vh4, f, a, b)
                xm += h6 * (vm + 2 * vm2 + 2 * vm3 + vm4)
                xh += h6 * (vh + 2 * vh2 + 2 * vh3 + vh4)
                vm += h6 * (am1 + 2 * am2 + 2 * am3 + am4)
                vh += h6 * (ah1 + 2 * ah2 + 2 * ah3 + ah4)
        out[trial] = row
    return out
