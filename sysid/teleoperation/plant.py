"""The slave on the unilateral wall, advanced exactly between servo ticks, and the sensors' quantisation.

Used by the batch loop of :mod:`sysid.teleoperation.simulate` (its single-run loop does the same
arithmetic on floats). The slave's state is relative to the wall: p = xs - x_wall (p > 0 presses
into it) and v = dp/dt.
"""

from __future__ import annotations

import numpy as np

from sysid.sampled import zoh_matrices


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
