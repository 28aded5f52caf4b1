"""The linear part of a rig's chain as one continuous state space, and its exact discretisation.

Built as a series connection of low-order blocks in physical coordinates (:mod:`._chain`'s
docstring): the drive (its pole, its roll-off) first, then the device (the plant, and its parallel
modes beside it), then the sensor's filters, so that the drive's and the device's states form the
leading block of the state, which the sensor's states do not act back on (what
:mod:`._substeps` advances on its own). Inputs: the command, a force at the motor (the actuator's
noise; the friction), the hand's anchor position and velocity, and on request the nonlinear force
of the plant's spring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sysid.errors import ParameterError
from sysid.models import FullModel, ReducedModel
from sysid.sampled import zoh_matrices
from sysid.simulated_rig._master import ModalChain, modal_form

__all__ = ["DeviceRows", "SampledChain", "chain_state_space", "device_rows", "latency_steps", "sampled_chain"]

_DERIVATIVE = {"position": 0, "velocity": 1, "acceleration": 2}


@dataclass(frozen=True)
class SampledChain:
    """y[k] = Cd x[k - lag] + Dd u[k - lag], x[k+1] = Ad x[k] + Bd u[k]; inputs (command, motor
    force disturbance, hand anchor position, its velocity[, the spring's nonlinear force])."""

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray
    lag: int

    def modal(self) -> ModalChain:
        return modal_form(self.Ad, self.Bd, self.Cd, self.Dd, lag=self.lag)


def latency_steps(latency_s: float, fs_hz: float) -> tuple[int, float]:
    """tau fs = d + phi, d whole, 0 <= phi < 1 (a hair below a whole number counts as whole)."""
    steps = latency_s * fs_hz
    d = int(math.floor(steps + 1e-9))
    return d, max(steps - d, 0.0)


def sampled_chain(rig, fs_hz: float, *, spring_input: bool = False) -> SampledChain:
    """The exact discretisation of the linear chain with its latency (:mod:`._chain`'s docstring)."""
    A, B, C, D = chain_state_space(rig, spring_input=spring_input)
    T = 1.0 / fs_hz
    d, phi = latency_steps(rig.latency_s, fs_hz)
    Ad, Bd = zoh_matrices(A, B, T)
    Ap, Bp = zoh_matrices(A, B, (1.0 - phi) * T)  # the part of the period before the sample
    return SampledChain(Ad, Bd, C @ Ap, C @ Bp + D, d + 1)


def _plant_state_space(plant: FullModel | ReducedModel):
    """(A, B, C) of the plant with inputs (motor force, hand anchor position, its velocity)."""
    if isinstance(plant, FullModel):
        A, B, C, _ = plant.state_space()
        return A, B, C
    m, b, k = plant.mass, plant.damping, plant.stiffness
    A = np.array([[0.0, 1.0], [-k / m, -b / m]])
    B = np.array([[0.0, 0.0, 0.0], [1.0 / m, 0.0, 0.0]])
    return A, B, np.array([[1.0, 0.0]])


def _device_state_space(rig):
    """(A, B, C) of the plant with its parallel modes beside it, each driven by the motor force and
    adding its position to the motor's; inputs (motor force, xu, vu)."""
    A, B, C = _plant_state_space(rig.plant)
    for mode in rig.parallel_modes:
        m, b, k = mode.mass, mode.damping, mode.stiffness
        n = A.shape[0]
        A = np.block([[A, np.zeros((n, 2))], [np.zeros((2, n)), np.array([[0.0, 1.0], [-k / m, -b / m]])]])
        B = np.vstack([B, np.array([[0.0, 0.0, 0.0], [1.0 / m, 0.0, 0.0]])])
        C = np.hstack([C, np.array([[1.0, 0.0]])])
    return A, B, C


@dataclass(frozen=True)
class DeviceRows:
    """Where the nonlinear forces enter and what they depend on, over the chain's leading block
    (the drive's states, then the device's): ``motor`` the column of a force at the motor,
    ``spring`` that of the force of the plant's spring (a single mode: on its mass; a two-mass
    master: on the motor, and its reaction on the handle), ``velocity`` the row of the motor's
    velocity, ``stretch`` the row of the spring's stretch (the position; xm - xh)."""

    motor: np.ndarray
    spring: np.ndarray
    velocity: np.ndarray
    stretch: np.ndarray

    @property
    def size(self) -> int:
        return self.motor.size


def device_rows(rig) -> DeviceRows:
    """The :class:`DeviceRows` of ``rig`` (the leading block of :func:`chain_state_space`)."""
    A, B, C = _device_state_space(rig)
    n_plant = 2 if isinstance(rig.plant, ReducedModel) else 4
    spring, stretch = np.zeros(A.shape[0]), np.zeros(A.shape[0])
    if isinstance(rig.plant, ReducedModel):
        spring[1], stretch[0] = 1.0 / rig.plant.mass, 1.0
    else:
        spring[[1, 3]] = 1.0 / rig.plant.motor_mass, -1.0 / rig.plant.handle_mass
        stretch[[0, 2]] = 1.0, -1.0
    assert n_plant <= A.shape[0]
    lead = _drive_states(rig)
    pad = np.zeros(lead)
    return DeviceRows(motor=np.concatenate([pad, B[:, 0]]), spring=np.concatenate([pad, spring]),
                      velocity=np.concatenate([pad, (C @ A)[0]]), stretch=np.concatenate([pad, stretch]))


def _drive_states(rig) -> int:
    return (1 if rig.drive_pole_hz else 0) + (2 if rig.drive_rolloff_hz else 0)


def _with_drive(rig, A, B, C):
    """The device behind the drive: the command through the gain, the pole and the roll-off to the
    motor force (the drive's states first); inputs (command, then the device's)."""
    force_in = B[:, :1]
    if rig.drive_pole_hz:
        p = 2 * np.pi * rig.drive_pole_hz
        n = A.shape[0]
        A = np.block([[np.array([[-p]]), np.zeros((1, n))], [force_in, A]])
        B = np.vstack([np.concatenate([[p * rig.drive_gain], np.zeros(B.shape[1])])[None, :],
                       np.hstack([np.zeros((n, 1)), B])])
        C = np.hstack([np.zeros((1, 1)), C])
    else:
        B = np.hstack([rig.drive_gain * force_in, B])
    if rig.drive_rolloff_hz:  # w^2/(s^2 + 2 zeta w s + w^2) ahead of the rest of the drive
        w, z = 2 * np.pi * rig.drive_rolloff_hz, rig.drive_rolloff_damping
        n = A.shape[0]
        A = np.block([[np.array([[0.0, 1.0], [-w * w, -2 * z * w]]), np.zeros((2, n))],
                      [B[:, :1] @ np.array([[1.0, 0.0]]), A]])
        B = np.vstack([np.hstack([np.array([[0.0], [w * w]]), np.zeros((2, B.shape[1] - 1))]),
                       np.hstack([np.zeros((n, 1)), B[:, 1:]])])
        C = np.hstack([np.zeros((1, 2)), C])
    return A, B, C


def chain_state_space(rig, *, spring_input: bool = False):
    """(A, B, C, D) of the linear chain, inputs (command, force disturbance, xu, vu[, the spring's
    nonlinear force]), no latency."""
    from scipy.signal import butter, tf2ss

    A, B, C = _device_state_space(rig)
    if spring_input:
        B = np.hstack([B, device_rows(rig).spring[_drive_states(rig):, None]])
    A, B, C = _with_drive(rig, A, B, C)
    D = np.zeros((1, B.shape[1]))
    order = _DERIVATIVE[rig.output_kind]
    if order >= 1:
        CB = C @ B
        if order == 2 and np.any(np.abs(CB) > 1e-12 * np.abs(C @ A @ B).max()):
            raise ParameterError("an acceleration output needs a plant of relative degree >= 2")
        C, D = C @ np.linalg.matrix_power(A, order), C @ np.linalg.matrix_power(A, order - 1) @ B
    C, D = rig.sensor_gain * C, rig.sensor_gain * D
    if rig.highpass_hz:
        h = 2 * np.pi * rig.highpass_hz
        if rig.highpass_order == 1:
            filt = tf2ss([1.0, 0.0], [1.0, h])
        else:
            filt = tf2ss(*butter(2, h, "highpass", analog=True))
        A, B, C, D = _series((A, B, C, D), filt)
    if rig.lowpass_hz:
        A, B, C, D = _series((A, B, C, D), tf2ss(*butter(rig.lowpass_order, 2 * np.pi * rig.lowpass_hz, analog=True)))
    return A, B, C, D


def _series(first, second):
    """Series connection: the (single) output of ``first`` drives the SISO ``second``."""
    A1, B1, C1, D1 = (np.atleast_2d(np.asarray(v, float)) for v in first)
    A2, B2, C2, D2 = (np.atleast_2d(np.asarray(v, float)) for v in second)
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1
