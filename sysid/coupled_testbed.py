"""An N-axis simulated testbed: a coupled master held by a hand per axis, an N-axis slave, an oblique wall.

The one-axis testbed (:mod:`sysid.testbed`) generalised to the masters people teleoperate with,
whose axes are coupled through the linkage and the cable drives. Its file is a contract, schema
``teleid-testbed`` with ``n_axes`` > 1 (SI units of a linear axis: kg, N/m, N s/m, m, N):

* ``master``: ``motor_mass``, ``handle_mass``, ``transmission_stiffness``, ``transmission_damping``,
  each an N x N symmetric positive definite matrix (the motors' inertias, the handle and linkage
  as the motors see it, the cable drives, whose off-diagonal entries are the coupling between
  axes); ``encoder_resolution`` (m per count), ``actuator_noise`` (N rms per axis),
  ``force_resolution`` (N per DAC step), ``force_limit`` (N per axis).
* ``user``: ``stiffness``, ``damping``, ``mass``: one value per axis (a hand per axis, holding the
  handle to the hand's intended position); ``drift`` (m rms of voluntary motion below 1 Hz).
* ``slave``: ``mass`` (one per axis), ``kp``, ``kd`` (the PD servo of every axis),
  ``force_sensor_noise`` (N rms per axis), ``encoder_resolution``.
* ``environment``: ``stiffness``, ``damping`` (the wall along its normal), ``position`` (where the
  surface crosses the normal through the origin, m) and ``normal`` (N components; normalised to unit
  length when read): the wall is the plane n . x = position, it pushes along n only while the slave
  presses into it, with the contact force Fc = k (n . x - position) + b (n . v) > 0.
* ``loop``: ``rate_hz``, ``delay_samples`` and optionally ``comm_delay_samples``, as the one-axis
  testbed's (:class:`sysid.testbed.LoopParams`).
* ``drive`` (optional): ``pole_hz`` (one per axis, null for none) and ``latency_s`` (one per axis):
  each axis's drive chain, put on its motor-force path as the one-axis testbed's ``drive.pole_hz``
  and ``sensor.latency_s`` are (:meth:`CoupledTestbed.drive_chains`).

The device (:meth:`CoupledTestbed.master_model`) is the one-axis two-mass master of Fig. 7a with
every mass, spring and damper a matrix: the motors x_m driven by the forces f, coupled through the
transmission (K_t, B_t) to the handle x_h, which the hand holds (k_u, b_u per axis) and moves with
(m_u per axis). With x = [x_m, x_h] (2N coordinates),

    [[M_m, 0], [0, M_h + diag(m_u)]] x'' + [[B_t, -B_t], [-B_t, B_t + diag(b_u)]] x'
        + [[K_t, -K_t], [-K_t, K_t + diag(k_u)]] x = [f, diag(k_u) x_u + diag(b_u) v_u],

a :class:`sysid.coupled.CoupledModel` of 2N coordinates whose first N are the motors the forces
drive and the encoders read. For N = 1 it is :meth:`sysid.testbed.Testbed.master_model`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from sysid.chain import Chain, Delay, DrivePole
from sysid.coupled import CoupledModel
from sysid.errors import InputError
from sysid.testbed import TESTBED_SCHEMA, LoopParams

__all__ = ["BUNDLED_COUPLED_TESTBEDS", "MAX_AXES", "CoupledEnvironment", "CoupledMaster", "CoupledSlave",
           "CoupledTestbed", "CoupledUser", "bundled_coupled_testbed", "coupled_testbed_from_dict",
           "is_coupled_dict"]

MAX_AXES = 16  # a surgical master has seven; more is a mistake in the file

Matrix = tuple[tuple[float, ...], ...]
Vector = tuple[float, ...]


@dataclass(frozen=True)
class CoupledMaster:
    motor_mass: Matrix  # kg, N x N
    handle_mass: Matrix  # kg, N x N: handle and linkage as the motors see them
    transmission_stiffness: Matrix  # N/m, N x N: cable drives and their coupling
    transmission_damping: Matrix  # N s/m, N x N
    encoder_resolution: float  # m per count of each motor encoder
    actuator_noise: float  # N rms, white, per motor
    force_resolution: float  # N per DAC step
    force_limit: float  # N, each motor's saturation


@dataclass(frozen=True)
class CoupledUser:
    stiffness: Vector  # N/m per axis, hand to its intended position
    damping: Vector  # N s/m per axis
    mass: Vector  # kg per axis, moving with the handle
    drift: float  # m rms of slow voluntary motion below 1 Hz


@dataclass(frozen=True)
class CoupledSlave:
    mass: Vector  # kg per axis
    kp: float  # N/m, each axis's PD position servo
    kd: float  # N s/m
    force_sensor_noise: float  # N rms per axis
    encoder_resolution: float  # m per count


@dataclass(frozen=True)
class CoupledEnvironment:
    stiffness: float  # N/m along the normal
    damping: float  # N s/m along the normal
    position: float  # m: the wall is the plane n . x = position
    normal: Vector  # unit vector, N components


@dataclass(frozen=True)
class CoupledTestbed:
    """An N-axis testbed (module docstring); matrices and per-axis values are tuples (hashable)."""

    master: CoupledMaster
    user: CoupledUser
    slave: CoupledSlave
    environment: CoupledEnvironment
    loop: LoopParams
    name: str = "3-axis"
    drive_pole_hz: tuple[float | None, ...] | None = None  # per axis; None: no drive section
    latency_s: Vector | None = None  # per axis

    @property
    def n_axes(self) -> int:
        return len(self.master.motor_mass)

    @property
    def normal(self) -> np.ndarray:
        return np.array(self.environment.normal)

    def master_model(self) -> CoupledModel:
        """The 2N-coordinate device [motors, handle] with the hands (module docstring)."""
        m, u = self.master, self.user
        n = self.n_axes
        Mm, Mh = np.array(m.motor_mass), np.array(m.handle_mass) + np.diag(u.mass)
        Kt, Bt = np.array(m.transmission_stiffness), np.array(m.transmission_damping)
        zero = np.zeros((n, n))
        M = np.block([[Mm, zero], [zero, Mh]])
        B = np.block([[Bt, -Bt], [-Bt, Bt + np.diag(u.damping)]])
        K = np.block([[Kt, -Kt], [-Kt, Kt + np.diag(u.stiffness)]])
        return CoupledModel(M, B, K)

    def motor_response(self, f_hz) -> np.ndarray:
        """G(j 2 pi f) [m/N] from the motor forces to the motor positions, (len(f), N, N)."""
        n = self.n_axes
        return self.master_model().response(f_hz)[:, :n, :n]

    def coupling_db(self, *, n_points: int = 2000) -> float:
        """How strongly the axes are coupled [dB]: the largest off-diagonal peak of the motor response
        against the diagonal's, over the structural band.

        Notes
        -----
        max over i != j of max_f |G_ij| / sqrt(max_f |G_ii| max_f |G_jj|), f over 0.5 to 2 times the
        N highest modes of :meth:`master_model` (where the cancellation filter works and the internal
        loop crosses), log-spaced. 0 dB: an axis moves as much from another's force as from its own.
        """
        modes = [m.frequency_hz for m in self.master_model().modes()][-self.n_axes:]
        f = np.geomspace(0.5 * min(modes), min(2.0 * max(modes), 0.45 * self.loop.rate_hz), n_points)
        G = np.abs(self.motor_response(f)).max(axis=0)
        d = np.sqrt(np.diag(G))
        ratio = G / np.outer(d, d)
        np.fill_diagonal(ratio, 0.0)
        return float(20 * np.log10(ratio.max()))

    def drive_chains(self) -> tuple[Chain, ...]:
        """Each axis's latency and drive pole on its motor-force path (none without a drive section)."""
        n = self.n_axes
        poles = self.drive_pole_hz or (None,) * n
        delays = self.latency_s or (0.0,) * n
        return tuple(Chain(((Delay(float(t)),) if t else ()) + ((DrivePole(float(p)),) if p is not None else ()))
                     for t, p in zip(delays, poles, strict=True))

    def ideal(self) -> CoupledTestbed:
        """The same testbed with every noise and quantisation switched off."""
        master = replace(self.master, encoder_resolution=0.0, actuator_noise=0.0, force_resolution=0.0)
        slave = replace(self.slave, force_sensor_noise=0.0, encoder_resolution=0.0)
        return replace(self, master=master, user=replace(self.user, drift=0.0), slave=slave,
                       name=self.name + "-ideal")

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"schema": TESTBED_SCHEMA, "schema_version": 1, "name": self.name, "n_axes": self.n_axes}
        for section in ("master", "user", "slave", "environment"):
            d[section] = {k: _plain(v) for k, v in vars(getattr(self, section)).items()}
        d["loop"] = {"rate_hz": self.loop.rate_hz, "delay_samples": self.loop.delay_samples}
        if self.loop.comm_delay_samples:
            d["loop"]["comm_delay_samples"] = self.loop.comm_delay_samples
        if self.drive_pole_hz is not None or self.latency_s is not None:
            d["drive"] = {"pole_hz": list(self.drive_pole_hz or (None,) * self.n_axes),
                          "latency_s": list(self.latency_s or (0.0,) * self.n_axes)}
        return d


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def is_coupled_dict(d) -> bool:
    """Whether a parsed testbed file describes an N-axis testbed (``n_axes`` other than 1)."""
    return isinstance(d, dict) and d.get("n_axes", 1) != 1


def _number(v, where: str, source: str, *, positive: bool = False, signed: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{source}: {where} = {v!r} is not a number")
    if not math.isfinite(v):
        raise InputError(f"{source}: {where} = {v!r} is not finite")
    if positive and v <= 0:
        raise InputError(f"{source}: {where} = {v!r} must be positive")
    if not signed and v < 0:
        raise InputError(f"{source}: {where} = {v!r} must not be negative")
    return float(v)


def _vector(v, n: int, where: str, source: str, *, positive: bool = True) -> Vector:
    if not isinstance(v, list) or len(v) != n:
        raise InputError(f"{source}: {where} must be a list of {n} numbers, one per axis")
    return tuple(_number(x, f"{where}[{i}]", source, positive=positive) for i, x in enumerate(v))


def _matrix(v, n: int, where: str, source: str) -> Matrix:
    """An N x N symmetric positive definite matrix."""
    if not isinstance(v, list) or len(v) != n or not all(isinstance(r, list) and len(r) == n for r in v):
        raise InputError(f"{source}: {where} must be an {n} x {n} matrix (a list of {n} rows of {n} numbers)")
    rows = tuple(tuple(_number(x, f"{where}[{i}][{j}]", source, signed=True) for j, x in enumerate(r))
                 for i, r in enumerate(v))
    a = np.array(rows)
    if not np.allclose(a, a.T, rtol=1e-9, atol=0):
        raise InputError(f"{source}: {where} must be symmetric (largest |A - A^T| = {np.max(np.abs(a - a.T)):.3g})")
    smallest = float(np.min(np.linalg.eigvalsh(a)))
    if not smallest > 0:
        raise InputError(f"{source}: {where} must be positive definite (smallest eigenvalue {smallest:.3g})")
    return rows


def _section(d: dict, name: str, source: str) -> dict:
    raw = d.get(name)
    if not isinstance(raw, dict):
        raise InputError(f"{source}: missing section {name!r}")
    return raw


def _key(raw: dict, section: str, key: str, source: str):
    if key not in raw:
        raise InputError(f"{source}: missing parameter {section}.{key}")
    return raw[key]


def _master(raw: dict, n: int, source: str) -> CoupledMaster:
    def mat(k):
        return _matrix(_key(raw, "master", k, source), n, f"master.{k}", source)

    def num(k):
        return _number(_key(raw, "master", k, source), f"master.{k}", source, positive=k == "force_limit")

    return CoupledMaster(motor_mass=mat("motor_mass"), handle_mass=mat("handle_mass"),
                         transmission_stiffness=mat("transmission_stiffness"),
                         transmission_damping=mat("transmission_damping"), encoder_resolution=num("encoder_resolution"),
                         actuator_noise=num("actuator_noise"), force_resolution=num("force_resolution"),
                         force_limit=num("force_limit"))


def _user(raw: dict, n: int, source: str) -> CoupledUser:
    return CoupledUser(stiffness=_vector(_key(raw, "user", "stiffness", source), n, "user.stiffness", source),
                       damping=_vector(_key(raw, "user", "damping", source), n, "user.damping", source),
                       mass=_vector(_key(raw, "user", "mass", source), n, "user.mass", source, positive=False),
                       drift=_number(_key(raw, "user", "drift", source), "user.drift", source))


def _slave(raw: dict, n: int, source: str) -> CoupledSlave:
    return CoupledSlave(mass=_vector(_key(raw, "slave", "mass", source), n, "slave.mass", source),
                        kp=_number(_key(raw, "slave", "kp", source), "slave.kp", source, positive=True),
                        kd=_number(_key(raw, "slave", "kd", source), "slave.kd", source),
                        force_sensor_noise=_number(raw.get("force_sensor_noise", 0.0), "slave.force_sensor_noise",
                                                   source),
                        encoder_resolution=_number(raw.get("encoder_resolution", 1e-6), "slave.encoder_resolution",
                                                   source))


def _environment(raw: dict, n: int, source: str) -> CoupledEnvironment:
    normal = _key(raw, "environment", "normal", source)
    if not isinstance(normal, list) or len(normal) != n:
        raise InputError(f"{source}: environment.normal must be a list of {n} numbers")
    vec = np.array([_number(x, f"environment.normal[{i}]", source, signed=True) for i, x in enumerate(normal)])
    norm = float(np.linalg.norm(vec))
    if not norm > 0:
        raise InputError(f"{source}: environment.normal is zero; it must give the wall's direction")
    return CoupledEnvironment(
        stiffness=_number(_key(raw, "environment", "stiffness", source), "environment.stiffness", source,
                          positive=True),
        damping=_number(_key(raw, "environment", "damping", source), "environment.damping", source),
        position=_number(raw.get("position", 0.0), "environment.position", source, signed=True),
        normal=tuple(float(x) for x in vec / norm))


def _loop(raw: dict, source: str) -> LoopParams:
    rate = _number(_key(raw, "loop", "rate_hz", source), "loop.rate_hz", source, positive=True)
    if rate > 1e6:
        raise InputError(f"{source}: loop.rate_hz = {rate} exceeds 1 MHz")
    samples = {}
    for key in ("delay_samples", "comm_delay_samples"):
        v = _number(raw.get(key, 0), f"loop.{key}", source)
        if v != int(v) or v > 1000:
            raise InputError(f"{source}: loop.{key} = {v!r} must be a whole number of samples (0-1000)")
        samples[key] = int(v)
    if "delay_samples" not in raw:
        raise InputError(f"{source}: missing parameter loop.delay_samples")
    return LoopParams(rate_hz=rate, **samples)


def _drive(raw, n: int, source: str) -> tuple[tuple[float | None, ...] | None, Vector | None]:
    if raw is None:
        return None, None
    if not isinstance(raw, dict) or set(raw) - {"pole_hz", "latency_s"}:
        raise InputError(f"{source}: section 'drive' of an N-axis testbed holds pole_hz and latency_s (per axis)")
    poles = raw.get("pole_hz")
    if poles is not None:
        if not isinstance(poles, list) or len(poles) != n:
            raise InputError(f"{source}: drive.pole_hz must be a list of {n} values (null: no pole on that axis)")
        poles = tuple(None if p is None else _number(p, f"drive.pole_hz[{i}]", source, positive=True)
                      for i, p in enumerate(poles))
    latency = raw.get("latency_s")
    if latency is not None:
        latency = _vector(latency, n, "drive.latency_s", source, positive=False)
        if max(latency) > 1.0:
            raise InputError(f"{source}: drive.latency_s = {max(latency)!r} exceeds 1 s")
    return poles, latency


def coupled_testbed_from_dict(d: dict, *, source: str = "testbed") -> CoupledTestbed:
    """A validated :class:`CoupledTestbed` from a parsed JSON object (module docstring).

    Raises :class:`InputError` naming the section and key of a missing, non-numeric, non-finite or
    out-of-range value, a matrix that is not symmetric positive definite, or a list of the wrong length.
    """
    if not isinstance(d, dict):
        raise InputError(f"{source}: expected a JSON object at the top level")
    if d.get("schema", TESTBED_SCHEMA) != TESTBED_SCHEMA:
        raise InputError(f"{source}: schema is {d.get('schema')!r}, expected {TESTBED_SCHEMA!r}")
    n = d.get("n_axes")
    if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= MAX_AXES:
        raise InputError(f"{source}: n_axes = {n!r} must be a whole number from 2 to {MAX_AXES}")
    poles, latency = _drive(d.get("drive"), n, source)
    return CoupledTestbed(master=_master(_section(d, "master", source), n, source),
                          user=_user(_section(d, "user", source), n, source),
                          slave=_slave(_section(d, "slave", source), n, source),
                          environment=_environment(_section(d, "environment", source), n, source),
                          loop=_loop(_section(d, "loop", source), source),
                          name=str(d.get("name", "N-axis"))[:200], drive_pole_hz=poles, latency_s=latency)


def _sym(diagonal, off: dict[tuple[int, int], float]) -> Matrix:
    a = np.diag(np.asarray(diagonal, dtype=float))
    for (i, j), v in off.items():
        a[i, j] = a[j, i] = v
    return tuple(tuple(float(x) for x in row) for row in a)


def _three_axis(name: str, stiffness_coupling: float, damping_coupling: float) -> CoupledTestbed:
    """The bundled three-axis master (data/README.md): the one-axis testbed's master and hand on each
    axis, a little different per axis, coupled through the cable drives and the linkage's joints."""
    kc, bc = stiffness_coupling, damping_coupling
    master = CoupledMaster(
        motor_mass=_sym([0.12, 0.10, 0.14], {}),
        handle_mass=_sym([0.08, 0.08, 0.08], {}),
        transmission_stiffness=_sym([18000.0, 15000.0, 21000.0], {(0, 1): -kc, (1, 2): -kc, (0, 2): -0.5 * kc}),
        transmission_damping=_sym([1.0, 1.0, 1.0], {(0, 1): -bc, (1, 2): -bc}),
        encoder_resolution=1e-6, actuator_noise=0.003, force_resolution=0.005, force_limit=20.0)
    normal = np.array([1.0, 0.7, 0.5])
    return CoupledTestbed(
        master=master,
        user=CoupledUser(stiffness=(160.0,) * 3, damping=(6.0,) * 3, mass=(0.25,) * 3, drift=5e-5),
        slave=CoupledSlave(mass=(0.03,) * 3, kp=150.0, kd=0.1, force_sensor_noise=0.005, encoder_resolution=1e-6),
        environment=CoupledEnvironment(stiffness=7500.0, damping=5.0, position=0.01,
                                       normal=tuple(float(x) for x in normal / np.linalg.norm(normal))),
        loop=LoopParams(rate_hz=5000.0, delay_samples=1), name=name)


# The bundled N-axis testbeds by name, each the file data/testbed-NAME.json (a test checks the files
# against these values); data/README.md says how they were chosen.
BUNDLED_COUPLED_TESTBEDS: dict[str, CoupledTestbed] = {
    "3-axis": _three_axis("3-axis", 100.0, 0.2),
    "3-axis-strong": _three_axis("3-axis-strong", 300.0, 0.3),
}


def bundled_coupled_testbed(name: str) -> CoupledTestbed:
    """The bundled N-axis testbed called ``name`` (:data:`BUNDLED_COUPLED_TESTBEDS`)."""
    if name not in BUNDLED_COUPLED_TESTBEDS:
        raise InputError(f"{name!r} is not a bundled N-axis testbed ({', '.join(BUNDLED_COUPLED_TESTBEDS)})")
    return BUNDLED_COUPLED_TESTBEDS[name]
