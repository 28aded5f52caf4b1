"""The bundled simulated testbed: a one-axis master held by a hand, a PD-servoed slave, a wall.

It stands in for the paper's pair of Impulse Engine joysticks (Sec. 5, Fig. 8). The parameter file
(``data/testbed.json``) is a contract: sections ``master``, ``user``, ``slave``, ``environment``,
``loop`` with the keys below, in SI units for a linear axis (kg, N/m, N s/m, m, N).

Master simulation (:func:`simulate_master`)
-------------------------------------------
State [xm, vm, xh, vh]; inputs: motor force Ff (held constant over each servo period, as a DAC does)
and the hand's anchor xu (the user's slow voluntary drift), see :meth:`FullModel.state_space`.

* Linear case (no Coulomb friction, no backlash): the state is advanced with the exact zero-order-hold
  discretisation x[k+1] = Ad x[k] + Bd u[k], Ad = expm(A T), Bd = int_0^T expm(A t) dt B, computed
  from one matrix exponential of the augmented matrix [[A, B], [0, 0]] T. The recursion runs in modal
  coordinates (Ad diagonalised; the modes are distinct), one first-order recursion per mode via
  ``scipy.signal.lfilter``: exact, vectorised, and fast enough for hour-long records.
* Nonlinear case (friction and/or backlash): fixed-step classical Runge-Kutta (RK4) with
  ``substeps`` steps per servo period, the inputs held over the period. Coulomb friction is
  regularised as Fc tanh(vm / v_eps) with v_eps = 1e-4 m/s (a stiff but smooth stand-in for sign(vm),
  resolved by the 50 kHz default substep); backlash is a dead zone of total width ``backlash`` in the
  transmission spring (the damper acts throughout, a simplification).

Non-idealities applied in both cases: force quantisation to the DAC step before the motor, additive
white actuator noise, encoder quantisation of the recorded position (round to the nearest count).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from .errors import InputError
from .models import FullModel

TESTBED_SCHEMA = "teleid-testbed"
MAX_TESTBED_BYTES = 1 << 20  # a testbed file is under 2 kB; refuse to parse anything huge


@dataclass(frozen=True)
class MasterParams:
    motor_mass: float  # kg, motor inertia reflected to the handle's axis
    handle_mass: float  # kg, handle and linkage
    transmission_stiffness: float  # N/m, cable drive
    transmission_damping: float  # N s/m
    encoder_resolution: float  # m per count of the motor encoder
    actuator_noise: float  # N rms, white, added to the motor force
    coulomb_friction: float  # N, at the motor
    backlash: float  # m, total dead band of the transmission
    force_resolution: float  # N per DAC step
    force_limit: float = 20.0  # N, the motor's saturation


@dataclass(frozen=True)
class UserParams:
    stiffness: float  # N/m, hand to ground
    damping: float  # N s/m
    drift: float  # m rms of slow voluntary motion below 1 Hz
    mass: float = 0.0  # kg of the hand, moving with the handle


@dataclass(frozen=True)
class SlaveParams:
    mass: float  # kg
    kp: float  # N/m, PD position servo
    kd: float  # N s/m
    force_sensor_noise: float  # N rms
    encoder_resolution: float = 1e-6  # m per count


@dataclass(frozen=True)
class EnvironmentParams:
    stiffness: float  # N/m, the wall (unilateral: pushes only when penetrated)
    damping: float  # N s/m
    position: float  # m, where the wall's surface is


@dataclass(frozen=True)
class LoopParams:
    rate_hz: float  # servo rate
    delay_samples: int  # computation delay, in servo periods


@dataclass(frozen=True)
class Testbed:
    master: MasterParams
    user: UserParams
    slave: SlaveParams
    environment: EnvironmentParams
    loop: LoopParams
    name: str = "default"

    def master_model(self) -> FullModel:
        """The linear master-with-hand model the recorder simulates (the fit's ground truth).

        The hand's mass moves with the handle, so the model's handle mass is handle + hand.
        """
        m, u = self.master, self.user
        return FullModel(
            motor_mass=m.motor_mass,
            handle_mass=m.handle_mass + u.mass,
            transmission_stiffness=m.transmission_stiffness,
            transmission_damping=m.transmission_damping,
            user_stiffness=u.stiffness,
            user_damping=u.damping,
        )

    def ideal(self) -> "Testbed":
        """The same testbed with every non-ideality of the master and the sensors switched off."""
        master = replace(
            self.master,
            encoder_resolution=0.0,
            actuator_noise=0.0,
            coulomb_friction=0.0,
            backlash=0.0,
            force_resolution=0.0,
        )
        user = replace(self.user, drift=0.0)
        slave = replace(self.slave, force_sensor_noise=0.0, encoder_resolution=0.0)
        return replace(self, master=master, user=user, slave=slave, name=self.name + "-ideal")

    def to_dict(self) -> dict:
        d = {"schema": TESTBED_SCHEMA, "schema_version": 1, "name": self.name}
        for section in _SECTIONS:
            d[section] = asdict(getattr(self, section))
        return d


# Defaults: see data/README.md for how they were chosen. The hand mode is near 3 Hz and the
# structural mode near 72 Hz, as on the paper's joystick (Sec. 5: 3 Hz and 70 Hz).
DEFAULT_TESTBED = Testbed(
    master=MasterParams(
        motor_mass=0.12,
        handle_mass=0.08,
        transmission_stiffness=18000.0,
        transmission_damping=2.0,
        encoder_resolution=1e-6,
        actuator_noise=0.003,
        coulomb_friction=0.0,
        backlash=0.0,
        force_resolution=0.005,
        force_limit=20.0,
    ),
    user=UserParams(stiffness=160.0, damping=6.0, drift=5e-5, mass=0.25),
    # Slave and wall (issue 5): the same kind of joystick pressed on a stiff force sensor, calibrated
    # so the standard contact loop goes unstable at lambda ~5.6 just above the structural mode
    # (74 Hz); see data/README.md and sysid/simulate.py for the reasoning.
    slave=SlaveParams(mass=0.12, kp=150.0, kd=0.1, force_sensor_noise=0.005, encoder_resolution=1e-6),
    environment=EnvironmentParams(stiffness=30000.0, damping=20.0, position=0.01),
    loop=LoopParams(rate_hz=5000.0, delay_samples=1),
)

_SECTIONS = {
    "master": MasterParams,
    "user": UserParams,
    "slave": SlaveParams,
    "environment": EnvironmentParams,
    "loop": LoopParams,
}
# Parameters that must be strictly positive; every other numeric one must be >= 0 (the wall's
# position may have either sign).
_POSITIVE = {
    "master": {"motor_mass", "handle_mass", "transmission_stiffness", "force_limit"},
    "user": {"stiffness", "damping"},
    "slave": {"mass", "kp"},
    "environment": {"stiffness"},
    "loop": {"rate_hz"},
}
_SIGNED = {("environment", "position")}


def testbed_from_dict(d: dict, *, source: str = "testbed") -> Testbed:
    """Build a validated :class:`Testbed` from a parsed JSON object.

    Raises :class:`InputError` naming the section and key for a missing, non-numeric, non-finite
    or out-of-range value. Keys not in the contract are ignored (files may carry notes).
    """
    if not isinstance(d, dict):
        raise InputError(f"{source}: expected a JSON object at the top level")
    schema = d.get("schema", TESTBED_SCHEMA)
    if schema != TESTBED_SCHEMA:
        raise InputError(f"{source}: schema is {schema!r}, expected {TESTBED_SCHEMA!r}")
    sections = {}
    for section, cls in _SECTIONS.items():
        raw = d.get(section)
        if not isinstance(raw, dict):
            raise InputError(f"{source}: missing section {section!r}")
        values = {}
        for f in fields(cls):
            key = f.name
            if key not in raw:
                if f.default is not MISSING:  # optional, has a default
                    continue
                raise InputError(f"{source}: missing parameter {section}.{key}")
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"{source}: {section}.{key} = {v!r} is not a number")
            if not math.isfinite(v):
                raise InputError(f"{source}: {section}.{key} = {v!r} is not finite")
            if (section, key) not in _SIGNED:
                if key in _POSITIVE[section] and v <= 0:
                    raise InputError(f"{source}: {section}.{key} = {v!r} must be positive")
                if v < 0:
                    raise InputError(f"{source}: {section}.{key} = {v!r} must not be negative")
            if section == "loop" and key == "delay_samples":
                if v != int(v) or v > 1000:
                    raise InputError(
                        f"{source}: loop.delay_samples = {v!r} must be a whole number of samples (0-1000)"
                    )
                values[key] = int(v)
            else:
                values[key] = float(v)
        sections[section] = cls(**values)
    if sections["loop"].rate_hz > 1e6:
        raise InputError(f"{source}: loop.rate_hz = {sections['loop'].rate_hz} exceeds 1 MHz")
    name = d.get("name", Path(source).stem)
    return Testbed(**sections, name=str(name)[:200])


def load_testbed(path: Path | str | None) -> Testbed:
    """Read a testbed JSON file; ``None`` gives the bundled default."""
    if path is None:
        return DEFAULT_TESTBED
    from .files import read_json

    d = read_json(path, what="testbed", max_bytes=MAX_TESTBED_BYTES)
    return testbed_from_dict(d, source=str(path))


def zoh_matrices(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: (Ad, Bd) from expm([[A, B], [0, 0]] dt)."""
    from scipy.linalg import expm

    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * dt_s)
    return E[:n, :n], E[:n, n:]


def drift_signal(n: int, fs_hz: float, rms_m: float, rng: np.random.Generator) -> np.ndarray:
    """Slow voluntary motion: white noise through a 2nd-order Butterworth low-pass at 0.5 Hz, scaled
    to ``rms_m`` (so its content lies below 1 Hz)."""
    if rms_m == 0 or n == 0:
        return np.zeros(n)
    from scipy.signal import butter, sosfilt

    sos = butter(2, 0.5, fs=fs_hz, output="sos")
    # Let the filter settle by running it over a lead-in of 4 s that is discarded.
    lead = int(4 * fs_hz)
    w = sosfilt(sos, rng.standard_normal(n + lead))[lead:]
    w -= w.mean()
    std = w.std()
    return w * (rms_m / std) if std > 0 else w


def _quantize(x: np.ndarray, step: float) -> np.ndarray:
    return x if step <= 0 else step * np.round(x / step)


def simulate_master(
    testbed: Testbed,
    force_n: np.ndarray,
    fs_hz: float,
    *,
    rng: np.random.Generator | None = None,
    substeps: int = 10,
) -> np.ndarray:
    """Play force sequences on the simulated master held by the hand; return encoder positions.

    Parameters
    ----------
    testbed : Testbed
    force_n : array, shape (n,) or (n_trials, n)
        Force commands [N], sample k held over [k T, (k+1) T).
    fs_hz : float
        Servo rate; T = 1/fs_hz.
    rng : numpy Generator
        Source of actuator noise and hand drift (required when the testbed has either).
    substeps : int
        RK4 steps per servo period in the nonlinear case.

    Returns
    -------
    position_m : array of the shape of ``force_n``
        The motor encoder reading xm(k T), sampled at the start of each period (before force k acts),
        quantised to the encoder resolution. The master starts at rest at xm = xh = 0.
    """
    force = np.atleast_2d(np.asarray(force_n, dtype=float))
    n_trials, n = force.shape
    m = testbed.master
    dt = 1.0 / fs_hz
    noisy = m.actuator_noise > 0 or testbed.user.drift > 0
    if noisy and rng is None:
        raise ValueError("simulate_master needs an rng for actuator noise and drift")

    applied = _quantize(force, m.force_resolution)
    applied = np.clip(applied, -m.force_limit, m.force_limit)
    if m.actuator_noise > 0:
        applied = applied + m.actuator_noise * rng.standard_normal(applied.shape)
    xu = np.stack([drift_signal(n, fs_hz, testbed.user.drift, rng) for _ in range(n_trials)])
    vu = np.gradient(xu, dt, axis=1) if n > 1 else np.zeros_like(xu)

    model = testbed.master_model()
    if m.coulomb_friction == 0 and m.backlash == 0:
        xm = _simulate_linear(model, applied, xu, vu, dt)
    else:
        xm = _simulate_nonlinear(model, m.coulomb_friction, m.backlash, applied, xu, vu, dt, substeps)
    xm = _quantize(xm, m.encoder_resolution)
    return xm.reshape(np.shape(force_n))


def _simulate_linear(model: FullModel, F, xu, vu, dt, chunk: int = 1 << 16) -> np.ndarray:
    """Exact ZOH recursion in modal coordinates (see the module docstring).

    Runs in chunks of ``chunk`` samples, carrying each mode's state across chunks, so memory stays
    small for hour-long records.
    """
    from scipy.signal import lfilter

    A, B, C, _ = model.state_space()
    Ad, Bd = zoh_matrices(A, B, dt)
    lam, V = np.linalg.eig(Ad)
    G = np.linalg.solve(V, Bd)  # modal input matrix (4 x 3)
    H = (C @ V).ravel()  # modal output row
    n_trials, n = F.shape
    xm = np.zeros(F.shape)
    for trial in range(n_trials):
        z_state = np.zeros(4, dtype=complex)
        for start in range(0, n, chunk):
            stop = min(start + chunk, n)
            u = np.stack([F[trial, start:stop], xu[trial, start:stop], vu[trial, start:stop]])
            drive = G @ u  # (4, m): modal input at each sample
            acc = np.zeros(stop - start)
            for i in range(4):
                # z_i[k+1] = lam_i z_i[k] + drive_i[k]: output z_i[k] is lfilter([0, 1], [1, -lam_i]).
                z, zf = lfilter([0.0, 1.0], [1.0, -lam[i]], drive[i], zi=[z_state[i]])
                z_state[i] = zf[0]
                acc += (H[i] * z).real
            xm[trial, start:stop] = acc
    return xm


def _simulate_nonlinear(model: FullModel, fc, backlash, F, xu, vu, dt, substeps) -> np.ndarray:
    """Fixed-step RK4 with friction and backlash; inputs held over each servo period.

    The state is four scalars, so the loop runs on Python floats (far faster than numpy on
    4-element arrays); trials are independent and run one after another.
    """
    mm, mh, km, bm, ku, bu = (float(v) for v in model.vector())
    g = backlash / 2.0
    inv_v_eps = 1.0 / 1e-4
    h = dt / substeps
    h2, h6 = 0.5 * h, h / 6.0
    tanh = math.tanh

    def accel(xm, vm, xh, vh, f, xu_k, vu_k):
        d = xm - xh
        if d > g:
            d -= g
        elif d < -g:
            d += g
        else:
            d = 0.0
        f_tr = km * d + bm * (vm - vh)
        f_m = f - f_tr - (fc * tanh(vm * inv_v_eps) if fc else 0.0)
        return f_m / mm, (f_tr - ku * (xh - xu_k) - bu * (vh - vu_k)) / mh

    n_trials, n = F.shape
    out = np.empty((n_trials, n))
    for trial in range(n_trials):
        xm = vm = xh = vh = 0.0
        Fs, XU, VU = F[trial].tolist(), xu[trial].tolist(), vu[trial].tolist()
        row = [0.0] * n
        for k in range(n):
            row[k] = xm
            f, a, b = Fs[k], XU[k], VU[k]
            for _ in range(substeps):
                am1, ah1 = accel(xm, vm, xh, vh, f, a, b)
                vm2, vh2 = vm + h2 * am1, vh + h2 * ah1
                am2, ah2 = accel(xm + h2 * vm, vm2, xh + h2 * vh, vh2, f, a, b)
                vm3, vh3 = vm + h2 * am2, vh + h2 * ah2
                am3, ah3 = accel(xm + h2 * vm2, vm3, xh + h2 * vh2, vh3, f, a, b)
                vm4, vh4 = vm + h * am3, vh + h * ah3
                am4, ah4 = accel(xm + h * vm3, vm4, xh + h * vh3, vh4, f, a, b)
                xm += h6 * (vm + 2 * vm2 + 2 * vm3 + vm4)
                xh += h6 * (vh + 2 * vh2 + 2 * vh3 + vh4)
                vm += h6 * (am1 + 2 * am2 + 2 * am3 + am4)
                vh += h6 * (ah1 + 2 * ah2 + 2 * ah3 + ah4)
        out[trial] = row
    return out
