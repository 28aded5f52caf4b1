"""A device with weak nonlinearities seen through the whole chain: Coulomb friction and a hardening spring.

The rig's chain (:mod:`._state_space`) stays linear, with the device's nonlinear forces as inputs:
f_c = -Fc tanh(v / V_EPS) at the motor (v the motor's velocity, V_EPS = 1e-4 m/s as on the
master's RK4 path) and f_s = -k3 c^3 on the plant's spring (c its stretch). The drive's and the
device's states, the leading block of the chain's state (the sensor's states do not act back on
them), are advanced over q substeps of h = T/q per sample by the exact zero-order hold of their
linear part, the nonlinear forces held over each substep at the mean of their values at its start
and at the end the start's forces predict (an exponential Heun method: exact for the linear part,
second order in h for the nonlinear forces; held at the start's value, first order, a hardening
spring's force lags by h/2 and takes a damping ratio of about (3 k3 c^2 / k) w h / 4 from a mode);
then the whole chain is run at the rate q fs with those forces as inputs (the same discretisation,
so its device states are the ones stepped) and every q-th sample kept: sample k is the sensor's
signal at k T - latency, as on the linear path.

q (:func:`substeps_for`) holds h at most 1/(SUBSTEPS_PER_PERIOD f_max), f_max the highest mode the
nonlinear forces follow (the plant's; with friction, which acts on the motor's velocity, also the
parallel modes'), and h Fc / (m V_EPS) at most FRICTION_STEP: near v = 0 the regularised friction
is a viscous damper Fc / V_EPS on the motor's mass m (the inverse of the summed inverse masses at
the motor), whose explicit (Heun) step is stable below 2.
"""

from __future__ import annotations

import math

import numpy as np

from sysid.models import ReducedModel
from sysid.sampled import zoh_matrices
from sysid.simulated_rig._master import modal_form, run_modal
from sysid.simulated_rig._state_space import DeviceRows, chain_state_space, device_rows, sampled_chain

__all__ = ["FRICTION_STEP", "SUBSTEPS_PER_PERIOD", "V_EPS", "spring_stretch", "substepped_output", "substeps_for"]

V_EPS = 1e-4  # m/s: the friction's regularisation, as on the master's RK4 path


SUBSTEPS_PER_PERIOD = 40  # substeps per period of the highest mode the nonlinear forces follow


FRICTION_STEP = 0.5  # h Fc / (m V_EPS): the regularised friction's explicit step


def substeps_for(rig, fs_hz: float) -> int:
    """The substeps q per sample (module docstring)."""
    plant = rig.plant
    modes = [plant.resonance_hz] if isinstance(plant, ReducedModel) else plant.resonances_hz()
    if rig.coulomb_friction_n > 0:
        modes += [m.resonance_hz for m in rig.parallel_modes]
    q = math.ceil(SUBSTEPS_PER_PERIOD * max(modes, default=0.0) / fs_hz)
    if rig.coulomb_friction_n > 0:
        motor_mass = plant.mass if isinstance(plant, ReducedModel) else plant.motor_mass
        m = 1.0 / (1.0 / motor_mass + sum(1.0 / p.mass for p in rig.parallel_modes))
        q = max(q, math.ceil(rig.coulomb_friction_n / (m * V_EPS) / (FRICTION_STEP * fs_hz)))
    return max(q, 1)


def _nonlinear_forces(rig, rows: DeviceRows, inputs: np.ndarray, fs_hz: float, q: int) -> np.ndarray:
    """The friction and the spring's force on the substep grid, (2, R, n q); ``inputs`` (4, R, n)
    the linear inputs (command, motor force, xu, vu), each held over its sample."""
    A, B, _, _ = chain_state_space(rig)
    lead = rows.size
    Ad, Bd = zoh_matrices(A[:lead, :lead], np.hstack([B[:lead], rows.motor[:, None], rows.spring[:, None]]),
                          1.0 / (q * fs_hz))
    linear, nonlinear = Bd[:, :4], Bd[:, 4:]
    fc, k3 = rig.coulomb_friction_n, rig.cubic_stiffness_n_per_m3
    watch = np.vstack([rows.velocity, rows.stretch])
    scale = np.array([[-fc], [-k3]])

    def forces(X):  # (2, R): the friction and the spring's force of the states X
        w = watch @ X
        w[0] = np.tanh(w[0] * (1.0 / V_EPS)) if fc else 0.0
        w[1] = w[1] ** 3
        return scale * w

    _, R, n = inputs.shape
    X = np.zeros((lead, R))
    out = np.empty((2, R, n * q))
    j = 0
    for k in range(n):
        drive = linear @ inputs[:, :, k]
        for _ in range(q):
            free = Ad @ X + drive
            start = forces(X)
            f = 0.5 * (start + forces(free + nonlinear @ start))
            out[:, :, j] = f
            X = free + nonlinear @ f
            j += 1
    return out


def substepped_output(rig, applied: np.ndarray, disturbances, fs_hz: float) -> np.ndarray:
    """The chain's noise-free output (R, n) for the applied command and the disturbances (force
    noise at the motor, xu, vu), the device's nonlinear forces included (module docstring)."""
    q = substeps_for(rig, fs_hz)
    inputs = np.stack([applied, *disturbances])
    forces = _nonlinear_forces(rig, device_rows(rig), inputs, fs_hz, q)
    fine = np.repeat(inputs, q, axis=2)
    fine[1] += forces[0]  # the friction acts where the force noise does, at the motor
    modal = sampled_chain(rig, q * fs_hz, spring_input=True).modal()
    y = np.stack([run_modal(modal, (*fine[:, t], forces[1, t])) for t in range(applied.shape[0])])
    return y[:, ::q]


def spring_stretch(rig, command_n, fs_hz: float) -> np.ndarray:
    """The linear device's spring stretch c (the position of a single mode, xm - xh of a two-mass
    master) at the samples, (R, n), for the command held over each sample, noise-free."""
    A, B, _, _ = chain_state_space(rig)
    rows = device_rows(rig)
    lead = rows.size
    Ad, Bd = zoh_matrices(A[:lead, :lead], B[:lead, :1], 1.0 / fs_hz)
    modal = modal_form(Ad, Bd, rows.stretch[None, :], np.zeros((1, 1)), lag=0)
    return np.stack([run_modal(modal, (u,)) for u in np.atleast_2d(command_n)])
