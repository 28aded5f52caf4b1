"""The position-force teleoperation controller (paper Fig. 3, 4 and 6), one servo tick at a time.

:class:`Controller` is what a user calls from a real-time loop: ``step(measurements) -> commands``
with all of its state explicit in :attr:`Controller.state` (copy it, inspect it, :meth:`reset` it).
The same class runs a whole batch of controllers at once (one per element of an array ``lam`` or a
list of compensations), which is how :mod:`sysid.teleoperation.simulate` sweeps force gains.

Timing (the conventions of :mod:`sysid.teleoperation.internal_loop`)
----------------------------------------------
At tick k the controller reads the master encoder xm[k], the slave encoder xs[k] and the force
sensor Fs[k] (all sampled at kT), and returns the master force command Ff_cmd[k] and the slave servo
force u[k]. The hardware applies both ``delay_samples`` = d ticks later and holds them for one period
(ZOH): Ff_applied[k] = Ff_cmd[k - d]. The controller keeps the last d commands so that the
cancellation filter runs on the *applied* force sequence, x_hat[k] = lfilter(b, a, Ff_applied)[k].

Per tick::

    Ff_cmd[k] = sat( -lam K_lam(z) Fs[k] - b_d fs (xm[k] - xm[k-1]) )    Eq. 4 (K_lam), Eq. 2 (b_d)
    x_hat[k]  = G_hat(z) Ff_applied[k]                                     Eq. 5, the exported filter
    xc[k]     = mu K_mu(z) (xm[k] - x_hat[k])                              Eq. 3 (K_mu), Eq. 5
    e[k]      = xc[k] - xs[k]
    u[k]      = sat( kp e[k] + kd fs (e[k] - e[k-1]) )                     the slave's PD servo

``sat`` clips at the device's force limit. Compensators (the names are a contract) only choose which
of K_lam, K_mu, G_hat and b_d are active: see :func:`compensation_for` and :data:`COMPENSATORS`.

Safety: a NaN, an infinity or an impossible sensor value (an encoder beyond ``position_range_m``
or a force beyond ``force_range_n``) latches a fault: from that tick on both force commands are zero
(the safe state of a haptic device: motors off), the filters are frozen, and :attr:`ControllerState.fault_tick`
records when it happened. :meth:`Controller.reset` clears it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from sysid.errors import ParameterError
from sysid.sampled import tdf2_step
from sysid.teleoperation.compensators import Compensation

# Sensor values beyond these are impossible on a desktop joystick pair and mean a broken sensor.
DEFAULT_POSITION_RANGE_M = 0.5


DEFAULT_FORCE_RANGE_N = 200.0


class Measurements(NamedTuple):
    """What the controller reads at tick k (floats, or arrays of the batch's shape)."""

    master_position_m: float
    slave_position_m: float
    slave_force_n: float


class Commands(NamedTuple):
    """What the controller returns at tick k (applied by the hardware ``delay_samples`` later)."""

    master_force_n: float  # Ff_cmd[k], saturated
    slave_force_n: float  # u[k], saturated
    slave_command_m: float  # xc[k]
    cancel_estimate_m: float  # x_hat[k] (0 without cancellation)
    fault: bool  # True once the safe state is latched


@dataclass
class ControllerState:
    """Everything the controller remembers between ticks (the only mutable part)."""

    tick: int = 0
    xm_prev: object = 0.0  # xm[k-1] (local damping's backward difference)
    e_prev: object = 0.0  # slave tracking error e[k-1]
    fifo: list = field(default_factory=list)  # the last d master commands, oldest first
    cancel_z: list = field(default_factory=list)  # transposed-direct-form-II delay lines
    command_z: list = field(default_factory=list)
    force_z: list = field(default_factory=list)
    fault: object = False  # latched safe state (bool, or bool array for a batch)
    fault_tick: object = -1  # tick at which the fault latched (-1: never)
    saturated_ticks: object = 0  # how many ticks the master command was clipped


def _normalise_ba(ba, *, where: str) -> tuple[list, list]:
    b = np.atleast_1d(np.asarray(ba[0], dtype=float))
    a = np.atleast_1d(np.asarray(ba[1], dtype=float))
    if b.ndim != 1 or a.ndim != 1 or len(a) == 0 or len(b) == 0:
        raise ParameterError(f"{where}: b and a must be non-empty 1-D coefficient arrays")
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(a))) or a[0] == 0:
        raise ParameterError(f"{where}: coefficients must be finite with a[0] != 0 (got a[0]={a[0]})")
    b, a = b / a[0], a / a[0]
    if len(a) > 1 and np.max(np.abs(np.roots(a))) >= 1.0:
        raise ParameterError(f"{where}: a pole lies on or outside the unit circle")
    n = max(len(a), len(b))
    return list(np.pad(b, (0, n - len(b)))), list(np.pad(a, (0, n - len(a))))


def _stack_ba(list_of_ba, *, where: str):
    """Per-element (b, a) -> coefficient lists whose entries are arrays over the batch."""
    norm = [_normalise_ba(ba, where=where) for ba in list_of_ba]
    n = max(len(b) for b, _ in norm)
    B = np.zeros((n, len(norm)))
    A = np.zeros((n, len(norm)))
    for j, (b, a) in enumerate(norm):
        B[: len(b), j] = b
        A[: len(a), j] = a
    return [B[i].copy() for i in range(n)], [A[i].copy() for i in range(n)]


class Controller:
    """Position-force controller with optional compensation; see the module docstring.

    Parameters (keyword-only)
    -------------------------
    rate_hz : float
        Servo rate fs [Hz].
    delay_samples : int
        d, the computation delay between a tick's measurement and its command taking effect.
    lam : float or array
        Force-feedback gain lambda (an array makes a batch of controllers).
    mu : float
        Position scale.
    kp, kd : float
        The slave's PD servo [N/m, N s/m].
    force_limit_n, slave_force_limit_n : float
        Saturation of the master and slave motor forces [N].
    compensation : Compensation or sequence of Compensation
        What is added to the standard loop (one per batch element, or one for all).
    position_range_m, force_range_n : float
        Sensor values beyond these (or non-finite ones) latch the safe state.

    Notes
    -----
    A scalar controller does its arithmetic on Python floats (a step costs a few microseconds);
    a batch one does the same arithmetic on numpy arrays, element by element, so the two agree
    exactly for the same inputs.
    """

    def __init__(
        self,
        *,
        rate_hz: float,
        delay_samples: int,
        lam,
        mu: float = 1.0,
        kp: float,
        kd: float,
        force_limit_n: float,
        slave_force_limit_n: float | None = None,
        compensation=Compensation(),
        position_range_m: float = DEFAULT_POSITION_RANGE_M,
        force_range_n: float = DEFAULT_FORCE_RANGE_N,
    ):
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ParameterError(f"{rate_hz=} must be a positive number of Hz")
        if int(delay_samples) != delay_samples or not 0 <= delay_samples <= 1000:
            raise ParameterError(f"{delay_samples=} must be a whole number of samples, 0 to 1000")
        if not (np.isfinite(force_limit_n) and force_limit_n > 0):
            raise ParameterError(f"{force_limit_n=} must be positive")
        lam_arr = np.asarray(lam, dtype=float)
        if lam_arr.ndim > 1 or not np.all(np.isfinite(lam_arr)) or np.any(lam_arr < 0):
            raise ParameterError(f"lam must be a finite non-negative scalar or 1-D array (got {lam!r})")
        comps = [compensation] if isinstance(compensation, Compensation) else list(compensation)
        if not comps or not all(isinstance(c, Compensation) for c in comps):
            raise ParameterError("compensation must be a Compensation or a sequence of them")
        self.batch = lam_arr.ndim == 1 or len(comps) > 1
        n = None
        if self.batch:
            sizes = {len(comps)} if len(comps) > 1 else set()
            if lam_arr.ndim == 1:
                sizes.add(lam_arr.size)
            if len(sizes) != 1:
                raise ParameterError(f"lam ({lam_arr.size}) and compensation ({len(comps)}) sizes differ")
            n = sizes.pop()
            if len(comps) == 1:
                comps = comps * n
        self.n = n
        self.rate_hz = float(rate_hz)
        self.delay_samples = int(delay_samples)
        self.mu = float(mu)
        self.kp = float(kp)
        self.kd_fs = float(kd) * self.rate_hz
        self.kd = float(kd)
        self.force_limit_n = float(force_limit_n)
        self.slave_force_limit_n = float(force_limit_n if slave_force_limit_n is None else slave_force_limit_n)
        self.position_range_m = float(position_range_m)
        self.force_range_n = float(force_range_n)
        self.compensations = tuple(comps)
        ident = (np.array([1.0]), np.array([1.0]))
        zero = (np.array([0.0]), np.array([1.0]))
        cancel = [c.cancel_ba if c.cancel_ba is not None else zero for c in comps]
        command = [c.command_filter_ba if c.command_filter_ba is not None else ident for c in comps]
        force = [c.force_filter_ba if c.force_filter_ba is not None else ident for c in comps]
        damping = np.array([float(c.damping) for c in comps])
        if np.any(damping < 0) or not np.all(np.isfinite(damping)):
            raise ParameterError("local damping must be finite and non-negative")
        self.has_cancel = any(c.cancel_ba is not None for c in comps)
        if self.batch:
            self.lam = np.broadcast_to(lam_arr, (n,)).astype(float)
            self._cancel = _stack_ba(cancel, where="cancellation filter")
            self._command = _stack_ba(command, where="command filter")
            self._force = _stack_ba(force, where="force filter")
            self._damp_fs = damping * self.rate_hz
        else:
            self.lam = float(lam_arr)
            self._cancel = tuple(map(lambda v: [float(x) for x in v], _normalise_ba(cancel[0], where="cancellation filter")))
            self._command = tuple(map(lambda v: [float(x) for x in v], _normalise_ba(command[0], where="command filter")))
            self._force = tuple(map(lambda v: [float(x) for x in v], _normalise_ba(force[0], where="force filter")))
            self._damp_fs = float(damping[0]) * self.rate_hz
        self.reset()

    @classmethod
    def from_testbed(cls, testbed, *, lam, mu: float = 1.0, compensation=Compensation(), **options):
        """A controller with the testbed's loop rate, delay, slave servo gains and force limit."""
        return cls(
            rate_hz=testbed.loop.rate_hz,
            delay_samples=testbed.loop.delay_samples,
            lam=lam,
            mu=mu,
            kp=testbed.slave.kp,
            kd=testbed.slave.kd,
            force_limit_n=testbed.master.force_limit,
            compensation=compensation,
            **options,
        )

    def _zeros(self):
        return np.zeros(self.n) if self.batch else 0.0

    def reset(self) -> None:
        """Back to rest: zero filter states and delay line, no fault."""
        z = self._zeros
        self.state = ControllerState(
            tick=0,
            xm_prev=None,
            e_prev=None,
            fifo=[z() for _ in range(self.delay_samples)],
            cancel_z=[z() for _ in range(len(self._cancel[0]) - 1)],
            command_z=[z() for _ in range(len(self._command[0]) - 1)],
            force_z=[z() for _ in range(len(self._force[0]) - 1)],
            fault=np.zeros(self.n, dtype=bool) if self.batch else False,
            fault_tick=np.full(self.n, -1) if self.batch else -1,
            saturated_ticks=np.zeros(self.n, dtype=int) if self.batch else 0,
        )

    def step(self, measurements) -> Commands:
        """One servo tick: read (xm, xs, Fs), return the commands (see the module docstring)."""
        xm, xs, fsn = measurements
        st = self.state
        ok = (abs(xm) <= self.position_range_m) & (abs(xs) <= self.position_range_m) & (
            abs(fsn) <= self.force_range_n
        )
        if self.batch:
            return self._step_batch(st, np.asarray(xm, float), np.asarray(xs, float), np.asarray(fsn, float), ok)
        if st.fault or not ok:
            if not st.fault:
                st.fault, st.fault_tick = True, st.tick
            st.tick += 1
            return Commands(0.0, 0.0, 0.0, 0.0, True)
        xm = float(xm)
        if st.xm_prev is None:  # first tick: no velocity yet, no error history
            st.xm_prev = xm
        lim = self.force_limit_n
        F = -self.lam * tdf2_step(*self._force, st.force_z, float(fsn)) - self._damp_fs * (xm - st.xm_prev)
        if F > lim or F < -lim:
            F = lim if F > 0 else -lim
            st.saturated_ticks += 1
        if self.delay_samples:
            applied = st.fifo.pop(0)
            st.fifo.append(F)
        else:
            applied = F
        xhat = tdf2_step(*self._cancel, st.cancel_z, applied) if self.has_cancel else 0.0
        xc = tdf2_step(*self._command, st.command_z, self.mu * (xm - xhat))
        e = xc - float(xs)
        if st.e_prev is None:
            st.e_prev = e
        u = self.kp * e + self.kd_fs * (e - st.e_prev)
        slim = self.slave_force_limit_n
        if u > slim or u < -slim:
            u = slim if u > 0 else -slim
        st.xm_prev, st.e_prev = xm, e
        st.tick += 1
        return Commands(F, u, xc, xhat, False)

    def _step_batch(self, st, xm, xs, fsn, ok) -> Commands:
        new_fault = ~ok & ~st.fault
        if new_fault.any():
            st.fault_tick = np.where(new_fault, st.tick, st.fault_tick)
            st.fault = st.fault | new_fault
        live = ~st.fault
        # Sanitised inputs keep the frozen filters finite; outputs are zeroed below.
        if not live.all():
            xm = np.where(live, xm, 0.0)
            xs = np.where(live, xs, 0.0)
            fsn = np.where(live, fsn, 0.0)
        if st.xm_prev is None:
            st.xm_prev = xm.copy()
        lim = self.force_limit_n
        F = -self.lam * tdf2_step(*self._force, st.force_z, fsn) - self._damp_fs * (xm - st.xm_prev)
        sat = np.abs(F) > lim
        if sat.any():
            st.saturated_ticks = st.saturated_ticks + sat
            F = np.minimum(np.maximum(F, -lim), lim)  # np.clip's values, without its overhead
        if not live.all():
            F = np.where(live, F, 0.0)
        if self.delay_samples:
            applied = st.fifo.pop(0)
            st.fifo.append(F)
        else:
            applied = F
        xhat = tdf2_step(*self._cancel, st.cancel_z, applied) if self.has_cancel else self._zeros()
        xc = tdf2_step(*self._command, st.command_z, self.mu * (xm - xhat))
        e = xc - xs
        if st.e_prev is None:
            st.e_prev = e.copy()
        slim = self.slave_force_limit_n
        u = np.minimum(np.maximum(self.kp * e + self.kd_fs * (e - st.e_prev), -slim), slim)
        if not live.all():
            u = np.where(live, u, 0.0)
        st.xm_prev, st.e_prev = xm, e
        st.tick += 1
        return Commands(F, u, xc, xhat, st.fault.copy())

