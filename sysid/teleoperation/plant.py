"""The plant between servo ticks: the master's drive chain, the slave on the wall, the sensors' quantisation.

Used by the loops of :mod:`sysid.teleoperation.simulate` (the single-run loop does the batch loop's
arithmetic on floats). The slave's state is relative to the wall: p = xs - x_wall (p > 0 presses
into it) and v = dp/dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sysid.sampled import zoh_matrices


@dataclass(frozen=True)
class DriveChain:
    """The master with the hand behind a delayed drive with a first-order pole, over one period T.

    State [xm, vm, xh, vh, fd] (fd the drive's force; identically 0 without a pole), and per tick k

        x[k+1] = Ad x[k] + b_early F[k - d - 1] + b_late F[k - d] + b_noise n[k] + (the hand's anchor),

    F the held force command, n the actuator noise at the motor (after the drive, held over the period).
    The anchor's terms are the master's own (the drive's state does not see the anchor).
    Arrays are read-only.
    """

    Ad: np.ndarray  # (5, 5)
    b_early: np.ndarray  # (5,) the command of tick k - d - 1, acting over the first phi T
    b_late: np.ndarray  # (5,) the command of tick k - d, over the rest of the period
    b_noise: np.ndarray  # (5,)
    delay_ticks: int  # d


def drive_chain(A: np.ndarray, B: np.ndarray, period_s: float, *, delay_s: float,
                pole_hz: float | None) -> DriveChain:
    """Exact sampled motor-force path e^{-s tau} D(s) of the master (A, B), D(s) = 1/(1 + s/(2 pi p)).

    Parameters
    ----------
    A, B : ndarray
        :meth:`sysid.models.FullModel.state_space`'s (4, 4) and (4, 3); B[:, 0] is the motor force's.
    period_s : float
        T [s].
    delay_s : float
        tau >= 0 [s], whole and fractional periods.
    pole_hz : float or None
        p [Hz]; None: the drive applies the command at once.

    Notes
    -----
    With tau = (d + phi) T (0 <= phi < 1, split as :func:`sysid.sampled.zoh_response` splits it),
    over [kT, (k+1)T) the drive sees command k - d - 1 for the first phi T and command k - d for the
    rest. Two exact ZOH sub-steps of the augmented system (Aa, Ba) (the pole's state appended,
    fd' = 2 pi p (F - fd), the motor pushed by fd), (A1, B1) over phi T and (A2, B2) over (1 - phi) T, give

        b_early = A2 B1,   b_late = B2,   Ad = expm(Aa T) (= A2 A1),

    so x[k] sampled at kT has the response z^-d (b_early z^-1 + b_late) through (zI - Ad)^-1: the
    exact ZOH response of e^{-s tau} Gf(s) D(s), the cancellation filter's chain
    (:func:`sysid.sampled.zoh_response`, Franklin, Powell & Workman, Sec. 4.4.5).
    """
    Aa = np.zeros((5, 5))
    Aa[:4, :4] = A
    noise = np.zeros((5, 1))
    noise[:4, 0] = B[:, 0]
    if pole_hz is None:
        command = noise  # the command is the motor force; fd stays 0
    else:
        wp = 2 * math.pi * pole_hz
        Aa[:4, 4] = B[:, 0]
        Aa[4, 4] = -wp
        command = np.zeros((5, 1))
        command[4, 0] = wp
    steps = delay_s / period_s
    d = int(math.floor(steps + 1e-9))
    phi = steps - d
    if phi < 1e-9:
        phi = 0.0
    Ad, Bd = zoh_matrices(Aa, np.hstack([command, noise]), period_s)
    _, B1 = zoh_matrices(Aa, command, phi * period_s)
    A2, B2 = zoh_matrices(Aa, command, (1.0 - phi) * period_s)
    chain = DriveChain(Ad=Ad, b_early=A2 @ B1[:, 0], b_late=B2[:, 0].copy(), b_noise=Bd[:, 1].copy(), delay_ticks=d)
    for a in (chain.Ad, chain.b_early, chain.b_late, chain.b_noise):
        a.flags.writeable = False
    return chain


def slave_matrices(ms: float, ke: float, be: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """[[Phi | Gamma]] (2 x 3) of each contact mode over h [s]: [p, v](t + h) = M @ [p, v, u](t).

    Notes
    -----
    Free: ms dv/dt = u. In contact: ms dv/dt = u - ke p - be v. Each is the exact zero-order-hold
    discretisation (:func:`sysid.sampled.zoh_matrices`) of its mode with the servo force u held.

    Returns
    -------
    free, contact : ndarray (2, 3)
    """
    Af = np.array([[0.0, 1.0], [0.0, 0.0]])
    Ac = np.array([[0.0, 1.0], [-ke / ms, -be / ms]])
    B = np.array([[0.0], [1.0 / ms]])
    Mf = np.hstack(zoh_matrices(Af, B, h))
    Mc = np.hstack(zoh_matrices(Ac, B, h))
    return Mf, Mc


def advance_slave(Z: np.ndarray, in_contact: np.ndarray, mats: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """One exact step of Z = [p, v, u] (3, n) in each element's mode; returns [p, v] (2, n)."""
    Mf, Mc = mats
    return np.where(in_contact, Mc @ Z, Mf @ Z)


def wall_contact(p: np.ndarray, v: np.ndarray, ke: float, be: float) -> np.ndarray:
    """Whether the wall pushes: penetrated (p > 0) with a positive contact force ke p + be v."""
    return (p > 0) & (ke * p + be * v > 0)


def always_contact(p: np.ndarray, v: np.ndarray, ke: float, be: float) -> np.ndarray:
    """A bilateral wall (it also pulls): always in contact."""
    return np.ones(np.shape(p), dtype=bool)


def quantize(x: np.ndarray, step: float) -> np.ndarray:
    """x rounded to the nearest multiple of ``step`` (half to even); ``step <= 0``: unchanged."""
    return x if step <= 0 else step * np.round(x / step)
