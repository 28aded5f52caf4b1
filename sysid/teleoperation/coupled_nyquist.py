"""The N-axis internal loop's stability limit: the generalised Nyquist criterion, and the per-axis checks it replaces.

The loop of :mod:`sysid.teleoperation.internal_loop` with every signal a vector of the N axes. At
tick k (d ticks of computation delay, D of communication delay each way):

* master: x_m = G_m(z) F_applied, G_m the sampled coupled master behind each axis's drive chain
  (:func:`sysid.teleoperation.coupled_plant.master_system`), F_applied[k] = F_cmd[k - d];
* compensator: x_c = mu (x_m - x_hat), x_hat = G_hat(z) F_applied (the coupled filter, its
  diagonal alone for ``per-axis``, none for ``standard``), reaching the slave z^-D later;
* slave: F_s = G_s(z) x_c, each axis's PD servo on the slave pressed on the wall,
  G_s = P_F (I + z^-d K(z) P_x)^-1 z^-d K(z), K(z) = kp + kd fs (1 - z^-1), P the slave's sampled
  contact mode (:func:`sysid.teleoperation.coupled_plant.slave_contact_system`);
* feedback: F_cmd = -lam z^-D F_s.

Cutting the loop at the gain gives the return matrix lam L(z),

    L(z) = mu z^-(d + 2D) G_s(z) (G_m(z) - G_hat(z)),

and the closed loop's characteristic equation det(I + lam L(z)) = prod_i (1 + lam l_i(z)) = 0, l_i
the eigenvalues of L. Every block is stable on its own, so by the generalised Nyquist criterion
(MacFarlane and Postlethwaite, "The generalized Nyquist stability criterion and multivariable
root loci", Int. J. Control 25(1), 1977) the loop first loses stability at the smallest lam > 0
for which -1/lam lies on one of the eigenvalue loci l_i(e^{jwT}), 0 <= w <= pi/T:
:func:`generalized_lambda_max`. For one axis it is :func:`sysid.teleoperation.internal_loop.lambda_max`.

What per-axis checks see (:func:`per_axis_limits`): axis i alone in its loop, the other axes
still, as one would check an axis at a time on the rig: its master's response G_m,ii (the others
free), its filter's G_hat_ii, its slave on the wall as that axis alone meets it (stiffness
k n_i^2 and damping b n_i^2: a motion along axis i presses n_i of itself into the wall, whose
force has n_i of itself along the axis). The coupled loop's limit follows from none of them: with
one frictionless contact G_s = n g_s n^T has rank one, so the loop's one non-zero eigenvalue is
mu z^-(d + 2D) g_s n^T (G_m - G_hat) n, the master seen along the wall's normal, cross terms
n_i n_j G_ij and all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.coupled_testbed import CoupledTestbed
from sysid.state_space import DiscreteStateSpace
from sysid.teleoperation.coupled_plant import master_system, slave_servo_system
from sysid.teleoperation.internal_loop import (
    StabilityLimit,
    default_grid,
    lambda_max_from_response,
    slave_contact_response,
)
from sysid.testbed import EnvironmentParams, SlaveParams

__all__ = ["CoupledLimit", "coupled_grid", "coupled_limit", "eigenloci", "generalized_lambda_max", "loop_matrix",
           "per_axis_limits", "slave_response"]


def slave_response(testbed: CoupledTestbed, f_hz) -> np.ndarray:
    """G_s(e^{jwT}) = F_s / x_c (len(f), N, N) of the servoed slave on the wall
    (:func:`sysid.teleoperation.coupled_plant.slave_servo_system`)."""
    return slave_servo_system(testbed).response(f_hz)


def loop_matrix(testbed: CoupledTestbed, f_hz, *, mu: float = 1.0, cancel: DiscreteStateSpace | None = None
                ) -> np.ndarray:
    """L(e^{jwT}) (len(f), N, N), the return matrix per unit force-feedback gain (module docstring)."""
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    loop = testbed.loop
    path = master_system(testbed).response(f)
    if cancel is not None:
        path = path - cancel.response(f)
    zi = np.exp(-2j * np.pi * f / loop.rate_hz)
    lag = mu * zi ** (loop.delay_samples + 2 * loop.comm_delay_samples)
    return lag[:, None, None] * (slave_response(testbed, f) @ path)


def eigenloci(L: np.ndarray) -> np.ndarray:
    """The eigenvalues of L at each frequency (len(f), N), each column one continuous locus.

    Notes
    -----
    ``numpy.linalg.eigvals`` orders the eigenvalues of each matrix arbitrarily; at each step of the
    (dense) grid the new ones are matched to the previous ones by the assignment of least total
    distance (``scipy.optimize.linear_sum_assignment``), so a locus is followed through the
    frequencies where two pass near each other.
    """
    from scipy.optimize import linear_sum_assignment

    ev = np.linalg.eigvals(L)
    out = np.empty_like(ev)
    out[0] = ev[0]
    for k in range(1, ev.shape[0]):
        _, cols = linear_sum_assignment(np.abs(out[k - 1][:, None] - ev[k][None, :]))
        out[k] = ev[k][cols]
    return out


def generalized_lambda_max(f_hz, L: np.ndarray) -> StabilityLimit:
    """The smallest lam > 0 for which -1/lam lies on an eigenvalue locus of L (the generalised Nyquist
    criterion, module docstring), and where.

    Each locus is searched as a one-axis locus is
    (:func:`sysid.teleoperation.internal_loop.lambda_max_from_response`: crossings of the negative
    real axis, interpolated between grid points); at DC, where the one-axis locus is real, a locus
    counts only where it is real too (a conjugate pair of eigenvalues of the real L(1) crosses nothing).
    """
    f = np.asarray(f_hz, dtype=float)
    loci = eigenloci(np.asarray(L, dtype=complex))
    best = StabilityLimit(float("inf"), float("nan"))
    for locus in loci.T:
        start = 1 if f[0] == 0.0 and abs(locus[0].imag) > 1e-9 * abs(locus[0]) else 0
        limit = lambda_max_from_response(f[start:], locus[start:])
        if limit.lambda_max < best.lambda_max:
            best = limit
    return best


def per_axis_limits(testbed: CoupledTestbed, f_hz, *, mu: float = 1.0, cancel: DiscreteStateSpace | None = None
                    ) -> tuple[StabilityLimit, ...]:
    """Each axis's one-axis limit, the other axes still (module docstring)."""
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    loop, s, e = testbed.loop, testbed.slave, testbed.environment
    path = master_system(testbed).response(f)
    if cancel is not None:
        path = path - cancel.response(f)
    zi = np.exp(-2j * np.pi * f / loop.rate_hz)
    lag = mu * zi ** (loop.delay_samples + 2 * loop.comm_delay_samples)
    out = []
    for i, ni in enumerate(testbed.normal):
        if ni == 0.0:  # the axis moves along the wall: alone, it never presses on it
            out.append(StabilityLimit(float("inf"), float("nan")))
            continue
        slave = SlaveParams(mass=s.mass[i], kp=s.kp, kd=s.kd, force_sensor_noise=0.0)
        wall = EnvironmentParams(stiffness=e.stiffness * ni * ni, damping=e.damping * ni * ni, position=e.position)
        gs = slave_contact_response(slave, wall, loop, f)
        out.append(lambda_max_from_response(f, lag * path[:, i, i] * gs))
    return tuple(out)


def coupled_grid(testbed: CoupledTestbed) -> np.ndarray:
    """The frequency grid of the predictions (:func:`sysid.teleoperation.internal_loop.default_grid`)."""
    return default_grid(testbed.loop.rate_hz, delay_samples=2 * testbed.loop.comm_delay_samples)


@dataclass(frozen=True)
class CoupledLimit:
    """The coupled loop's predicted limit and, beside it, what each axis checked alone predicts."""

    coupled: StabilityLimit
    per_axis: tuple[StabilityLimit, ...]

    @property
    def per_axis_min(self) -> float:
        """The per-axis checks' verdict: the loop is stable below the smallest of them."""
        return min(p.lambda_max for p in self.per_axis)


def coupled_limit(testbed: CoupledTestbed, *, mu: float = 1.0, cancel: DiscreteStateSpace | None = None,
                  f_hz=None) -> CoupledLimit:
    """The generalised Nyquist limit of the loop with the filter ``cancel`` (None: the standard loop),
    and each axis's one-axis limit."""
    f = coupled_grid(testbed) if f_hz is None else np.asarray(f_hz, dtype=float)
    L = loop_matrix(testbed, f, mu=mu, cancel=cancel)
    return CoupledLimit(generalized_lambda_max(f, L), per_axis_limits(testbed, f, mu=mu, cancel=cancel))
