"""The slave on the unilateral wall, advanced exactly between servo ticks (see :mod:`sysid.teleoperation.simulate`)."""

from __future__ import annotations

import numpy as np

from sysid.sampled import zoh_matrices


def slave_matrices(ms, ke, be, h):
    """[[Phi | Gamma]] (2 x 3) of each contact mode over h: [p, v](t+h) = M @ [p, v, u](t)."""
    Af = np.array([[0.0, 1.0], [0.0, 0.0]])
    Ac = np.array([[0.0, 1.0], [-ke / ms, -be / ms]])
    B = np.array([[0.0], [1.0 / ms]])
    Mf = np.hstack(zoh_matrices(Af, B, h))
    Mc = np.hstack(zoh_matrices(Ac, B, h))
    return Mf, Mc


def advance_slave(Z, in_contact, mats):
    """One exact step of each mode for Z = [p, v, u] (3, n) (state relative to the wall), chosen
    per element; returns [p, v] (2, n)."""
    Mf, Mc = mats
    return np.where(in_contact, Mc @ Z, Mf @ Z)


def wall_contact(p, v, ke, be):
    return (p > 0) & (ke * p + be * v > 0)


def always_contact(p, v, ke, be):
    return np.ones(np.shape(p), dtype=bool)


def quantize(x, step):
    return x if step <= 0 else step * np.round(x / step)

