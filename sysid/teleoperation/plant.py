"""The plant between servo ticks: the master with the hand behind its drive chain, the slave on the wall.

:func:`plant_matrices` discretises the testbed once (exact zero-order hold over a period T);
:func:`float_stepper` and :func:`array_stepper` advance those same matrices over one period, for one
run on Python floats and for a batch on numpy arrays, inside the one tick loop of
:mod:`sysid.teleoperation.simulate`. The two agree to rounding (the batch sums its matrix products
in BLAS's order), and each run of a batch is independent of the others.

The master's state is [xm, vm, xh, vh] (motor and handle), with the drive's force fd appended when
the testbed has a drive chain. A master with one mode (a rigid testbed,
:meth:`sysid.testbed.Testbed.master_model` a :class:`~sysid.models.ReducedModel`) has its handle
where its motor is: its (xh, vh) rows repeat its (xm, vm) rows, so the two are the same motion (to
rounding). The slave's state is relative to the wall: p = xs - x_wall (p > 0 presses into it) and
v = dp/dt.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sysid.chain import DrivePole
from sysid.sampled import zoh_matrices
from sysid.testbed import Testbed

__all__ = ["DriveChain", "PlantMatrices", "Stepper", "array_stepper", "drive_chain", "float_stepper",
           "plant_matrices", "slave_matrices"]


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


def _wall_contact(p: np.ndarray, v: np.ndarray, ke: float, be: float) -> np.ndarray:
    """Whether the wall pushes: penetrated (p > 0) with a positive contact force ke p + be v."""
    return (p > 0) & (ke * p + be * v > 0)


def _always_contact(p: np.ndarray, v: np.ndarray, ke: float, be: float) -> np.ndarray:
    """A bilateral wall (it also pulls): always in contact."""
    return np.ones(np.shape(p), dtype=bool)


@dataclass(frozen=True)
class PlantMatrices:
    """The plant over one period T of the testbed's loop (read-only arrays).

    Attributes
    ----------
    Ad, Bd : ndarray (4, 4), (4, 3)
        The master with the hand, state [xm, vm, xh, vh], inputs [Ff, xu, vu].
    slave, slave_sub : (free, contact)
        [[Phi | Gamma]] (2, 3) of each contact mode over T and over T / substeps.
    chain : DriveChain or None
        The master behind the testbed's latency and drive pole (None: neither).
    ke, be : float
        The wall's stiffness [N/m] and damping [N s/m].
    substeps : int
    """

    Ad: np.ndarray
    Bd: np.ndarray
    slave: tuple[np.ndarray, np.ndarray]
    slave_sub: tuple[np.ndarray, np.ndarray]
    chain: DriveChain | None
    ke: float
    be: float
    substeps: int

    @property
    def n_states(self) -> int:
        """The master's state size: 4, or 5 behind a drive chain."""
        return 4 if self.chain is None else 5


def plant_matrices(testbed: Testbed, period_s: float, substeps: int) -> PlantMatrices:
    """Exact ZOH matrices of the master with the hand (and its drive chain) and of both slave modes
    over T and T/substeps."""
    A, B, _, _ = testbed.master_model().state_space()
    if A.shape[0] == 2:  # one mass: the handle moves with the motor (module docstring)
        A = np.block([[A, np.zeros((2, 2))], [np.zeros((2, 2)), A]])
        B = np.vstack([B, B])
    Ad, Bd = zoh_matrices(A, B, period_s)
    chain = None
    drive = testbed.drive_chain()
    if drive.factors:
        pole = drive.get(DrivePole)
        chain = drive_chain(A, B, period_s, delay_s=drive.delay_s, pole_hz=None if pole is None else pole.values()[0])
    ms, ke, be = testbed.slave.mass, testbed.environment.stiffness, testbed.environment.damping
    slave = slave_matrices(ms, ke, be, period_s)
    slave_sub = slave_matrices(ms, ke, be, period_s / substeps)
    for a in (Ad, Bd, *slave, *slave_sub):
        a.flags.writeable = False
    return PlantMatrices(Ad, Bd, slave, slave_sub, chain, ke, be, substeps)


@dataclass(frozen=True)
class Stepper:
    """The plant of one run (floats) or of a batch (arrays), one period at a time.

    Attributes
    ----------
    master : (x, F, k) -> x
        The master's state after the period [kT, (k+1)T), from its state x at kT and the force
        command F the DAC holds over the period (the actuator noise and the hand's anchor of tick
        k are the stepper's own).
    slave : (p, v, u, contact) -> (p, v, contact, Fc)
        The slave's state after the period with the servo force u held, whether the wall pushes on
        it then (the mode of the next period) and with what force, Fc = ke p + be v or 0.
    x0, p0, contact0, Fc0
        The master's state, the slave's position relative to the wall, its contact and the contact
        force at the first tick.
    """

    master: Callable[[Any, Any, int], Any]
    slave: Callable[[Any, Any, Any, Any], tuple[Any, Any, Any, Any]]
    x0: Any
    p0: Any
    contact0: Any
    Fc0: Any


def float_stepper(plant: PlantMatrices, anchor: np.ndarray, noise: np.ndarray, *, xu0: float, p0: float,
                  bilateral: bool) -> Stepper:
    """The plant of one run on Python floats: the matrices' products written out term by term.

    Parameters
    ----------
    plant : PlantMatrices
    anchor : ndarray (n, n_states)
        The hand's anchor's part of each period's x[k+1]: Bd[:, 1] xu(kT + T/2) + Bd[:, 2] vu(kT + T/2)
        (zero in the drive's row).
    noise : ndarray (n,)
        The actuator noise at the motor [N].
    xu0, p0 : float
        Where the run starts [m]: the master and the hand at rest at the anchor's first position
        xu0, the slave at rest at p0 relative to the wall.
    bilateral : bool
        A wall that also pulls (always in contact).
    """
    an = noise.tolist()
    dr = [anchor[:, i].tolist() for i in range(plant.n_states)]
    ke, be = plant.ke, plant.be
    x0 = (xu0, 0.0, xu0, 0.0, 0.0)[:plant.n_states]
    if plant.chain is None:
        (a00, a01, a02, a03), (a10, a11, a12, a13), (a20, a21, a22, a23), (a30, a31, a32, a33) = plant.Ad.tolist()
        b0, b1, b2, b3 = plant.Bd[:, 0].tolist()
        dr0, dr1, dr2, dr3 = dr

        def master(x, F, k):
            x0, x1, x2, x3 = x
            F = F + an[k]  # the actuator noise acts with the command at the motor
            return (a00 * x0 + a01 * x1 + a02 * x2 + a03 * x3 + b0 * F + dr0[k],
                    a10 * x0 + a11 * x1 + a12 * x2 + a13 * x3 + b1 * F + dr1[k],
                    a20 * x0 + a21 * x1 + a22 * x2 + a23 * x3 + b2 * F + dr2[k],
                    a30 * x0 + a31 * x1 + a32 * x2 + a33 * x3 + b3 * F + dr3[k])
    else:
        master = _float_chained_master(plant.chain, dr, an)
    (f00, f01, f02), (f10, f11, f12) = plant.slave[0].tolist()
    (c00, c01, c02), (c10, c11, c12) = plant.slave[1].tolist()
    sub_free, sub_contact = plant.slave_sub
    substeps = plant.substeps

    def slave(p, v, u, inc):
        if inc:
            p1, v1 = c00 * p + c01 * v + c02 * u, c10 * p + c11 * v + c12 * u
        else:
            p1, v1 = f00 * p + f01 * v + f02 * u, f10 * p + f11 * v + f12 * u
        Fc = ke * p1 + be * v1
        if bilateral:
            return p1, v1, True, Fc
        inc1 = p1 > 0 and Fc > 0
        if inc1 != inc:  # the mode switched within the period: redo it in sub-steps
            Z = np.array([[p], [v], [u]])
            for _ in range(substeps):
                zp, zv = float(Z[0, 0]), float(Z[1, 0])
                Z[:2] = (sub_contact if zp > 0 and ke * zp + be * zv > 0 else sub_free) @ Z
            p1, v1 = float(Z[0, 0]), float(Z[1, 0])
            Fc = ke * p1 + be * v1
            inc1 = p1 > 0 and Fc > 0
        return p1, v1, inc1, Fc if inc1 else 0.0

    inc0 = bilateral or (p0 > 0 and ke * p0 + be * 0.0 > 0)
    return Stepper(master, slave, x0, p0, inc0, ke * p0 + be * 0.0 if inc0 else 0.0)


def _float_chained_master(chain: DriveChain, dr: list[list[float]], an: list[float]):
    """:func:`float_stepper`'s master behind the drive chain (:class:`DriveChain`'s recursion)."""
    ((g00, g01, g02, g03, g04), (g10, g11, g12, g13, g14), (g20, g21, g22, g23, g24),
     (g30, g31, g32, g33, g34), (g40, g41, g42, g43, g44)) = chain.Ad.tolist()
    e0, e1, e2, e3, e4 = chain.b_early.tolist()
    l0, l1, l2, l3, l4 = chain.b_late.tolist()
    n0, n1, n2, n3, n4 = chain.b_noise.tolist()
    dr0, dr1, dr2, dr3 = dr[:4]  # the anchor does not drive the drive's force
    m = chain.delay_ticks + 1
    held = [0.0] * m  # the drive's delay line: slot k % m holds the command of tick k - m

    def master(x, F, k):
        x0, x1, x2, x3, x4 = x
        i = k % m
        early, held[i] = held[i], F
        late = held[(k + 1) % m]
        na = an[k]
        return (g00 * x0 + g01 * x1 + g02 * x2 + g03 * x3 + g04 * x4 + e0 * early + l0 * late + n0 * na + dr0[k],
                g10 * x0 + g11 * x1 + g12 * x2 + g13 * x3 + g14 * x4 + e1 * early + l1 * late + n1 * na + dr1[k],
                g20 * x0 + g21 * x1 + g22 * x2 + g23 * x3 + g24 * x4 + e2 * early + l2 * late + n2 * na + dr2[k],
                g30 * x0 + g31 * x1 + g32 * x2 + g33 * x3 + g34 * x4 + e3 * early + l3 * late + n3 * na + dr3[k],
                g40 * x0 + g41 * x1 + g42 * x2 + g43 * x3 + g44 * x4 + e4 * early + l4 * late + n4 * na)

    return master


def array_stepper(plant: PlantMatrices, anchor: np.ndarray, noise: np.ndarray, *, xu0, p0: np.ndarray,
                  bilateral: bool) -> Stepper:
    """The plant of a batch on numpy arrays, one column per run (see :func:`float_stepper`).

    ``anchor`` is (n, n_states, runs or 1), ``xu0`` a number or (runs,) and ``p0`` (runs,); the
    master's state is an array (n_states, runs).
    """
    runs = p0.size
    contact_of = _always_contact if bilateral else _wall_contact
    ke, be = plant.ke, plant.be
    chain = plant.chain
    if chain is None:
        Ad, bF = plant.Ad, plant.Bd[:, 0:1]

        def master(X, F, k):
            return Ad @ X + bF * (F + noise[k]) + anchor[k]
    else:
        Ag, b_early, b_late, b_noise = chain.Ad, chain.b_early[:, None], chain.b_late[:, None], chain.b_noise[:, None]
        m = chain.delay_ticks + 1
        held = [np.zeros(runs) for _ in range(m)]  # the drive's delay line: slot k % m holds tick k - m

        def master(X, F, k):
            i = k % m
            early, held[i] = held[i], F
            late = held[(k + 1) % m]
            return Ag @ X + b_early * early + b_late * late + anchor[k] + b_noise * noise[k]
    mats, sub_mats = plant.slave, plant.slave_sub
    Z = np.empty((3, runs))

    def slave(p, v, u, in_contact):
        Z[0], Z[1], Z[2] = p, v, u
        p1, v1 = _advance_slave(Z, in_contact, mats)
        next_contact = contact_of(p1, v1, ke, be)
        switched = next_contact != in_contact
        if switched.any():  # redo those periods in sub-steps
            idx = np.nonzero(switched)[0]
            Zs = Z[:, idx]
            for _ in range(plant.substeps):
                Zs[:2] = _advance_slave(Zs, contact_of(Zs[0], Zs[1], ke, be), sub_mats)
            p1[idx], v1[idx] = Zs[0], Zs[1]
            next_contact[idx] = contact_of(Zs[0], Zs[1], ke, be)
        # the mode of the next period and its contact force, from the same values
        return p1, v1, next_contact, np.where(next_contact, ke * p1 + be * v1, 0.0)

    X = np.zeros((plant.n_states, runs))
    X[0] = X[2] = xu0
    v0 = np.zeros(runs)
    contact0 = contact_of(p0, v0, ke, be)
    return Stepper(master, slave, X, p0, contact0, np.where(contact0, ke * p0 + be * v0, 0.0))


def _advance_slave(Z: np.ndarray, in_contact: np.ndarray, mats: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """One exact step of Z = [p, v, u] (3, n) in each element's mode; returns [p, v] (2, n)."""
    Mf, Mc = mats
    return np.where(in_contact, Mc @ Z, Mf @ Z)
