"""The N-axis master held by a hand per axis, logging its motor encoders (:func:`simulate_axes_master`).

The device is :meth:`sysid.coupled_testbed.CoupledTestbed.master_model` behind each axis's drive
chain, sampled exactly (:func:`axes_master_system`, the zero-order hold of
:func:`sysid.state_space.delayed_zoh`, which the contact loop of
:mod:`sysid.teleoperation.coupled_loop` runs at its rate too). As for one axis
(:mod:`sysid.simulated_rig._master`): each force command is quantised to the DAC step and clipped at
the force limit before the drive, white actuator noise acts at each motor, each hand drifts below
1 Hz (independently per axis), and each motor encoder's reading is quantised to its resolution,
sample k taken before force k acts.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from sysid.coupled_testbed import CoupledTestbed
from sysid.errors import ParameterError
from sysid.simulated_rig._master import drift_signal, quantize
from sysid.state_space import DiscreteStateSpace, delayed_zoh, drive_augmented

__all__ = ["axes_master_system", "simulate_axes_master"]


@lru_cache(maxsize=8)
def axes_master_system(testbed: CoupledTestbed, fs_hz: float) -> DiscreteStateSpace:
    """The sampled master at ``fs_hz``: inputs [force commands, actuator noise at the motors, the hands'
    anchors x_u, their velocities v_u] (N each), outputs [motor positions x_m, handle positions x_h,
    handle velocities v_h] (N each). The commands pass each axis's drive and latency; the noise and
    the anchors act undelayed, at the motors and on the handle through the hands."""
    n = testbed.n_axes
    A, B, _, _ = testbed.master_model().state_space()  # state [x_m, x_h, v_m, v_h], inputs the 2N coordinates
    chains = testbed.drive_chains()
    B_force = B[:, :n]
    Aa, B_cmd = drive_augmented(A, B_force, [c.drive_tf() for c in chains])
    pad = np.zeros((Aa.shape[0] - A.shape[0], n))
    hand = B[:, n:]
    inputs = [B_cmd, np.vstack([B_force, pad]), np.vstack([hand @ np.diag(testbed.user.stiffness), pad]),
              np.vstack([hand @ np.diag(testbed.user.damping), pad])]
    C = np.zeros((3 * n, Aa.shape[0]))
    C[:n, :n] = np.eye(n)
    C[n:2 * n, n:2 * n] = np.eye(n)
    C[2 * n:, 3 * n:4 * n] = np.eye(n)
    delays = [c.delay_s for c in chains] + [0.0] * (3 * n)
    return delayed_zoh(Aa, np.hstack(inputs), C, fs_hz, delays)


def simulate_axes_master(testbed: CoupledTestbed, force_n, fs_hz: float, *,
                         rng: np.random.Generator | None = None) -> np.ndarray:
    """Play N-axis force sequences on the simulated master held by the hands; return the encoder positions.

    Parameters
    ----------
    testbed : CoupledTestbed
    force_n : array (samples, N) or (trials, samples, N)
        Force commands [N], sample k held over [k T, (k+1) T).
    fs_hz : float
        The sample rate; T = 1/fs_hz.
    rng : numpy Generator
        Source of the actuator noise and the hands' drift (required when the testbed has either).

    Returns
    -------
    position_m : array of the shape of ``force_n``
        Each motor encoder's reading at kT, quantised; the master starts at rest at zero.
    """
    force = np.asarray(force_n, dtype=float)
    n = testbed.n_axes
    one = force.ndim == 2
    force = force[None] if one else force
    if force.ndim != 3 or force.shape[2] != n:
        raise ParameterError(f"force_n has shape {np.shape(force_n)}: expected (samples, {n}) or "
                             f"(trials, samples, {n})")
    m = testbed.master
    noisy = m.actuator_noise > 0 or testbed.user.drift > 0
    if noisy and rng is None:
        raise ParameterError("simulate_axes_master needs an rng for actuator noise and drift")
    trials, samples, _ = force.shape
    applied = np.clip(quantize(force, m.force_resolution), -m.force_limit, m.force_limit)
    noise = m.actuator_noise * rng.standard_normal(force.shape) if rng is not None and m.actuator_noise > 0 \
        else np.zeros_like(force)
    xu = np.stack([np.stack([drift_signal(samples, fs_hz, testbed.user.drift, rng) for _ in range(n)], axis=1)
                   for _ in range(trials)])
    vu = np.gradient(xu, 1.0 / fs_hz, axis=1) if samples > 1 else np.zeros_like(xu)
    system = axes_master_system(testbed, float(fs_hz))
    U = np.concatenate([applied, noise, xu, vu], axis=2)  # (trials, samples, 4N)
    A_t, B_t, C_t = system.A.T, system.B.T, system.C[:n].T
    x = np.zeros((trials, system.n_states))
    out = np.empty_like(force)
    for k in range(samples):
        out[:, k] = x @ C_t
        x = x @ A_t + U[:, k] @ B_t
    out = quantize(out, m.encoder_resolution)
    return out[0] if one else out
