"""The N-axis plant between servo ticks: the coupled master behind its drives, the slave on the oblique wall.

Everything here is an exact zero-order-hold system at the loop rate, made once per testbed by
:func:`sysid.state_space.delayed_zoh`, the discretisation the coupled cancellation filter is made
with (:mod:`sysid.cancellation.coupled_filter`), so the loop's prediction
(:mod:`sysid.teleoperation.coupled_nyquist`), its simulation (:mod:`sysid.teleoperation.coupled_loop`)
and the filter see one sampled master.

* :func:`master_plant`: the device of :meth:`sysid.coupled_testbed.CoupledTestbed.master_model`
  with every motor's drive chain (its latency, whole and fractional ticks, and its drive pole), the
  inputs [force commands (N), actuator noise at the motors (N), the hands' anchors x_u (N) and
  v_u (N)], the outputs [motor positions x_m (N), handle positions x_h (N), handle velocities
  v_h (N)] sampled at kT. The commands pass the drives and their latencies; the noise acts at the
  motors after them, and the anchors on the handle through the hands, undelayed.
* :func:`master_system`: its motor-force-to-motor-position part, what the Nyquist prediction uses.
* :func:`slave_modes`: the slave's exact step in each contact mode (free, pressing on the wall).
* :func:`slave_contact_system`: the slave held on the wall, from its servo forces to its positions
  and the sensed force; :func:`slave_servo_system`: the same with each axis's PD servo and the
  computation delay, from the position commands to the sensed force, for the prediction.

The slave's state is relative to the wall: p = x_s - position n (so n . p > 0 presses into the wall)
and v = dp/dt. In contact, M_s v' = u - n Fc with Fc = k n . p + b n . v; free, M_s v' = u.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sysid.coupled_testbed import CoupledTestbed
from sysid.sampled import zoh_matrices
from sysid.simulated_rig import axes_master_system
from sysid.state_space import DiscreteStateSpace, delayed_zoh

__all__ = ["SlaveModes", "master_plant", "master_system", "slave_contact_system", "slave_modes", "slave_servo_system"]


def master_plant(testbed: CoupledTestbed) -> DiscreteStateSpace:
    """The sampled master with its drives, noise and anchor inputs at the loop rate (module docstring):
    :func:`sysid.simulated_rig.axes_master_system`, the system ``teleid record`` plays too."""
    return axes_master_system(testbed, testbed.loop.rate_hz)


def master_system(testbed: CoupledTestbed) -> DiscreteStateSpace:
    """From the N force commands to the N motor positions (:func:`master_plant`'s first block)."""
    plant = master_plant(testbed)
    n = testbed.n_axes
    return DiscreteStateSpace(plant.A, plant.B[:, :n], plant.C[:n], np.zeros((n, n)), plant.sample_rate_hz)


@dataclass(frozen=True)
class SlaveModes:
    """[[Phi | Gamma]] (2N, 3N) of the slave's state [p, v] with the servo forces u held, per contact
    mode, over T and over T / substeps (read-only)."""

    free: np.ndarray
    contact: np.ndarray
    free_sub: np.ndarray
    contact_sub: np.ndarray
    substeps: int


def _continuous(testbed: CoupledTestbed, contact: bool) -> tuple[np.ndarray, np.ndarray]:
    n = testbed.n_axes
    m_inv = np.diag(1.0 / np.array(testbed.slave.mass))
    nn = np.outer(testbed.normal, testbed.normal)
    ke, be = (testbed.environment.stiffness, testbed.environment.damping) if contact else (0.0, 0.0)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-ke * m_inv @ nn, -be * m_inv @ nn]])
    B = np.vstack([np.zeros((n, n)), m_inv])
    return A, B


@lru_cache(maxsize=8)
def slave_modes(testbed: CoupledTestbed, substeps: int = 8) -> SlaveModes:
    """The slave's exact ZOH step in each contact mode over T and T / ``substeps``, memoised."""
    T = 1.0 / testbed.loop.rate_hz
    out = []
    for h in (T, T / substeps):
        for contact in (False, True):
            Phi, Gamma = zoh_matrices(*_continuous(testbed, contact), h)
            M = np.hstack([Phi, Gamma])
            M.setflags(write=False)
            out.append(M)
    return SlaveModes(out[0], out[1], out[2], out[3], substeps)


def slave_contact_system(testbed: CoupledTestbed) -> DiscreteStateSpace:
    """The slave pressed on the wall: inputs its servo forces u (N), outputs [p (N), Fs = n Fc (N)] at kT.

    Fs is what the force sensor reads (the wall's force on the slave, along its normal, positive
    while pressing), without its noise.
    """
    n = testbed.n_axes
    A, B = _continuous(testbed, True)
    nrm = testbed.normal
    e = testbed.environment
    C = np.vstack([np.hstack([np.eye(n), np.zeros((n, n))]),
                   np.outer(nrm, np.concatenate([e.stiffness * nrm, e.damping * nrm]))])
    return delayed_zoh(A, B, C, testbed.loop.rate_hz, [0.0] * n)


def slave_servo_system(testbed: CoupledTestbed) -> DiscreteStateSpace:
    """The servoed slave pressed on the wall, from the position commands x_c (N) to the sensed force F_s (N).

    Notes
    -----
    Per tick, each axis's PD servo on its tracking error e[k] = x_c[k] - x_s[k],
    u[k] = kp e[k] + kd fs (e[k] - e[k-1]), acts d = ``loop.delay_samples`` ticks later on the
    slave's sampled contact mode (:func:`slave_contact_system`). Closed, with the state [slave,
    the last d servo forces, e[k-1]]: a stable system whose response is finite at every frequency.
    Along the wall the slave is a free mass, a pole at z = 1 of the open contact mode that the
    servo moves inside, so the one-axis form P_F (I + z^-d K P_x)^-1 z^-d K cannot be evaluated at DC.
    """
    n, d = testbed.n_axes, testbed.loop.delay_samples
    contact = slave_contact_system(testbed)
    ns = 2 * n
    Phi, Gam = contact.A, contact.B
    Cp, CF = contact.C[:n], contact.C[n:]
    kp = testbed.slave.kp
    kd_fs = testbed.slave.kd * testbed.loop.rate_hz
    nz = ns + d * n + n
    # u[k] = U_z z[k] + U_x x_c[k], the servo force from the state and the command
    U_z = np.zeros((n, nz))
    U_z[:, :ns] = -(kp + kd_fs) * Cp
    U_z[:, ns + d * n:] = -kd_fs * np.eye(n)
    U_x = (kp + kd_fs) * np.eye(n)
    A = np.zeros((nz, nz))
    B = np.zeros((nz, n))
    A[:ns, :ns] = Phi
    if d == 0:
        A[:ns] += Gam @ U_z
        B[:ns] = Gam @ U_x
    else:
        A[:ns, ns + (d - 1) * n:ns + d * n] = Gam  # the force of d ticks ago
        A[ns:ns + n] = U_z
        B[ns:ns + n] = U_x
        for i in range(1, d):
            A[ns + i * n:ns + (i + 1) * n, ns + (i - 1) * n:ns + i * n] = np.eye(n)
    A[ns + d * n:, :ns] = -Cp  # e[k] = x_c[k] - x_s[k], remembered
    B[ns + d * n:] = np.eye(n)
    C = np.hstack([CF, np.zeros((n, nz - ns))])
    return DiscreteStateSpace(A, B, C, np.zeros((n, n)), testbed.loop.rate_hz)
