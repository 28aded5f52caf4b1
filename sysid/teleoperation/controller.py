"""The position-force teleoperation controller (paper Fig. 3, 4 and 6), one servo tick at a time.

Three objects, one job each, and one law:

* :class:`ControllerParams` -- the gains, limits and compensation of one controller, frozen and
  checked once (the compensation's filters normalised to a[0] = 1, equal lengths, poles inside
  the unit circle).
* :class:`Controller` -- what a user calls from a real-time loop: ``step(measurements) ->
  commands`` on Python floats, with all of its state explicit in :attr:`Controller.state` (copy it,
  inspect it, :meth:`Controller.reset` it).
* :class:`BatchController` -- the same law on numpy arrays, one element per
  :class:`ControllerParams` of a batch (e.g. every gain and compensator of a sweep), for the
  simulator. For the same inputs element i returns exactly, bit for bit, what
  ``Controller(params[i])`` returns: both run the one function that holds the law below, on
  floats and on arrays (:mod:`sysid.teleoperation.elementwise`).

Timing (the conventions of :mod:`sysid.teleoperation.internal_loop`)
--------------------------------------------------------------------
At tick k the controller reads the master encoder xm[k], the slave encoder xs[k] and the force
sensor Fs[k] (all sampled at kT), and returns the master force command Ff_cmd[k] and the slave servo
force u[k]. The hardware applies both ``delay_samples`` = d ticks later and holds them for one period
(ZOH): Ff_applied[k] = Ff_cmd[k - d]. The controller keeps the last d commands so that the
cancellation filter runs on the *applied* force sequence, x_hat[k] = lfilter(b, a, Ff_applied)[k].
A communication delay of D = ``comm_delay_samples`` ticks each way lies between the master's side
and the slave's: the force reading reaches the master's side D ticks late and the position command
the slave's side D ticks late (before the first tick both channels held their first value: at
rest).

Per tick::

    Ff[k]     = sat( -lam K_lam(z) Fs[k - D] - b_d fs (xm[k] - xm[k-1]) )  Eq. 4 (K_lam), Eq. 2 (b_d)
    Ff_cmd[k] = Ff[k], or with the passivity controller sat( Ff[k] - alpha[k] v[k] )  (below)
    x_hat[k]  = G_hat(z) Ff_applied[k]                                      Eq. 5, the exported filter
    xc[k]     = mu K_mu(z) (xm[k] - x_hat[k])                               Eq. 3 (K_mu), Eq. 5
    e[k]      = xc[k - D] - xs[k]
    u[k]      = sat( kp e[k] + kd fs (e[k] - e[k-1]) )                      the slave's PD servo

``sat`` clips at the device's force limit. On the first tick xm[k-1] = xm[k] and e[k-1] = e[k] (no
velocity yet). The filters run as transposed direct form II (:func:`sysid.sampled.tdf2_step`).
Compensators only choose which of K_lam, K_mu, G_hat, b_d and the passivity controller are active:
see :func:`sysid.teleoperation.compensators.compensation_for`.

Passivity observer and controller (B. Hannaford and J.-H. Ryu, "Time-domain passivity control of
haptic interfaces", IEEE Trans. Robotics and Automation 18(1), 2002), one-port, at the master's
force port: everything behind the motor (this controller, the channel, the slave, the wall) is a
one-port network driven by the master's velocity v[k] = fs (xm[k] - xm[k-1]) and answering with the
force Ff. The observer integrates the energy that flows into that network, and the controller (in
impedance causality: velocity in, force out) adds the damping alpha that keeps it non-negative::

    W[k]     = E[k-1] - T Ff[k] v[k]                       energy observed with this tick's force
    alpha[k] = -W[k] / (T v[k]^2)  if W[k] < 0, else 0     the added damping [N s/m]
    Ff_cmd[k] = sat( Ff[k] - alpha[k] v[k] )
    E[k]     = W[k] + T alpha[k] v[k]^2 = max(W[k], 0)     (E[k-1] - T Ff_cmd[k] v[k] when sat clips)

T = 1/fs and E[-1] = 0. As in the 2002 formulation the observer pairs the force output at tick k
with the velocity measured at tick k. When the limit clips the damped command, it clips on the
side that opposes v[k] (Ff[k] is already within the limit and the damping only pushes against the
motion), so the network absorbs T sat |v[k]| >= 0 and E[k] stays non-negative there too. Every
compensator runs the observer (``passivity_energy_j`` in the commands: with the others it only
observes); ``passivity`` and ``cancellation+passivity`` also run the controller, whose total
dissipation sum T (Ff[k] - Ff_cmd[k]) v[k] is :attr:`ControllerState.dissipated_j`.

Safety: a NaN, an infinity or an impossible sensor value (an encoder beyond ``position_range_m``
or a force beyond ``force_range_n``) latches a fault: from that tick on every command is zero
(the safe state of a haptic device: motors off), the filters are frozen, and the state's
``fault_tick`` records when it happened. ``reset()`` clears it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from sysid.errors import ParameterError
from sysid.sampled import check_stable, tdf2_step
from sysid.teleoperation.compensators import STANDARD, Compensation
from sysid.teleoperation.elementwise import ARRAYS, FLOATS, Elementwise
from sysid.testbed import Testbed

__all__ = [
    "Controller",
    "BatchController",
    "ControllerParams",
    "NormalisedFilter",
    "Measurements",
    "Commands",
    "ControllerState",
]

# Sensor values beyond these are impossible on a desktop joystick pair and mean a broken sensor.
DEFAULT_POSITION_RANGE_M = 0.5


DEFAULT_FORCE_RANGE_N = 200.0


MAX_DELAY_SAMPLES = 1000


@dataclass(frozen=True)
class NormalisedFilter:
    """A stable discrete filter ready to run: ``b`` and ``a`` in powers of z^-1, of equal length,
    ``a[0] = 1`` (``scipy.signal.lfilter``'s convention)."""

    b: tuple[float, ...]
    a: tuple[float, ...]

    @classmethod
    def from_ba(cls, ba, *, where: str) -> NormalisedFilter:
        """Check (b, a) (:func:`sysid.sampled.check_stable`), divide by a[0] and zero-pad the
        shorter of the two."""
        b = np.atleast_1d(np.asarray(ba[0], dtype=float))
        a = np.atleast_1d(np.asarray(ba[1], dtype=float))
        check_stable(b, a, where=where)
        b, a = b / a[0], a / a[0]
        n = max(len(a), len(b))
        return cls(tuple(float(x) for x in np.pad(b, (0, n - len(b)))),
                   tuple(float(x) for x in np.pad(a, (0, n - len(a)))))

    @property
    def order(self) -> int:
        return len(self.a) - 1

    @property
    def is_identity(self) -> bool:
        """y[k] = x[k] exactly (a TDF2 step of order 0 with b0 = 1 is ``1.0 * x``)."""
        return self.b == (1.0,) and self.a == (1.0,)


IDENTITY = NormalisedFilter((1.0,), (1.0,))
ZERO = NormalisedFilter((0.0,), (1.0,))


def _check_number(name: str, value, *, positive: bool, finite: bool = True) -> float:
    """``value`` as a float, refused unless positive (or non-negative) and, with ``finite``, finite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if math.isnan(v) or v < 0 or (positive and v == 0) or (finite and math.isinf(v)):
        sign = "positive" if positive else "non-negative"
        raise ParameterError(f"{name}={value!r} must be a {sign}{' finite' if finite else ''} number")
    return v


def _check_samples(name: str, value) -> int:
    d = _check_number(name, value, positive=False)
    if isinstance(value, bool) or not d.is_integer() or d > MAX_DELAY_SAMPLES:
        raise ParameterError(f"{name}={value!r} must be a whole number of samples, 0 to {MAX_DELAY_SAMPLES}")
    return int(d)


@dataclass(frozen=True, kw_only=True)
class ControllerParams:
    """Gains, limits and compensation of one controller, checked once when made.

    Parameters
    ----------
    rate_hz : float
        Servo rate fs [Hz].
    delay_samples : int
        d, the computation delay between a tick's measurement and its command taking effect
        (0 to 1000).
    lam : float
        Force-feedback gain lambda (>= 0).
    kp, kd : float
        The slave's PD servo [N/m, N s/m].
    force_limit_n, slave_force_limit_n : float
        Saturation of the master and slave motor forces [N].
    mu : float
        Position scale (> 0).
    compensation : Compensation
        What is added to the standard loop (:mod:`sysid.teleoperation.compensators`).
    comm_delay_samples : int
        D, the communication delay each way between the master's side and the slave's (0 to 1000).
    position_range_m, force_range_n : float
        Sensor values beyond these (or non-finite ones) latch the safe state.

    Attributes
    ----------
    force_filter, command_filter : NormalisedFilter
        K_lam and K_mu (the identity when the compensation has none).
    cancel_filter : NormalisedFilter or None
        G_hat (None without cancellation).
    damping_ns_per_m : float
        b_d of the compensation.
    """

    rate_hz: float
    delay_samples: int
    lam: float
    kp: float
    kd: float
    force_limit_n: float
    slave_force_limit_n: float
    mu: float = 1.0
    compensation: Compensation = STANDARD
    comm_delay_samples: int = 0
    position_range_m: float = DEFAULT_POSITION_RANGE_M
    force_range_n: float = DEFAULT_FORCE_RANGE_N
    force_filter: NormalisedFilter = field(init=False, repr=False)
    command_filter: NormalisedFilter = field(init=False, repr=False)
    cancel_filter: NormalisedFilter | None = field(init=False, repr=False)
    damping_ns_per_m: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        def put(name, value):
            object.__setattr__(self, name, value)

        put("rate_hz", _check_number("rate_hz", self.rate_hz, positive=True))
        put("delay_samples", _check_samples("delay_samples", self.delay_samples))
        put("comm_delay_samples", _check_samples("comm_delay_samples", self.comm_delay_samples))
        for name in ("lam", "kp", "kd"):
            put(name, _check_number(name, getattr(self, name), positive=False))
        for name in ("force_limit_n", "slave_force_limit_n", "mu"):
            put(name, _check_number(name, getattr(self, name), positive=True))
        for name in ("position_range_m", "force_range_n"):  # infinity: no range check
            put(name, _check_number(name, getattr(self, name), positive=True, finite=False))
        c = self.compensation
        if not isinstance(c, Compensation):
            raise ParameterError(f"compensation must be a Compensation (got {type(c).__name__})")
        put("damping_ns_per_m", _check_number("local damping", c.damping, positive=False))
        put("force_filter", IDENTITY if c.force_filter_ba is None
            else NormalisedFilter.from_ba(c.force_filter_ba, where="force filter"))
        put("command_filter", IDENTITY if c.command_filter_ba is None
            else NormalisedFilter.from_ba(c.command_filter_ba, where="command filter"))
        put("cancel_filter", None if c.cancel_ba is None
            else NormalisedFilter.from_ba(c.cancel_ba, where="cancellation filter"))

    @classmethod
    def from_testbed(cls, testbed: Testbed, *, lam: float, mu: float = 1.0, compensation: Compensation = STANDARD,
                     **options) -> ControllerParams:
        """The testbed's loop rate, delays, slave servo gains and force limit (both motors are the
        same kind of joystick, so the slave's limit is the master's); ``options`` are the sensor
        ranges."""
        return cls(
            rate_hz=testbed.loop.rate_hz,
            delay_samples=testbed.loop.delay_samples,
            comm_delay_samples=testbed.loop.comm_delay_samples,
            lam=lam,
            mu=mu,
            kp=testbed.slave.kp,
            kd=testbed.slave.kd,
            force_limit_n=testbed.master.force_limit,
            slave_force_limit_n=testbed.master.force_limit,
            compensation=compensation,
            **options,
        )

    @property
    def kd_fs(self) -> float:
        """kd fs [N/m]: the PD servo's derivative gain per backward difference."""
        return self.kd * self.rate_hz

    @property
    def damping_fs(self) -> float:
        """b_d fs [N/m]: the local damping per backward difference of the encoder."""
        return self.damping_ns_per_m * self.rate_hz


class Measurements(NamedTuple):
    """What the controller reads at tick k."""

    master_position_m: float
    slave_position_m: float
    slave_force_n: float


class Commands(NamedTuple):
    """What the controller returns at tick k (the forces are applied by the hardware ``delay_samples``
    later): floats from a :class:`Controller`, arrays over the batch from a :class:`BatchController`."""

    master_force_n: Any  # Ff_cmd[k], saturated
    slave_force_n: Any  # u[k], saturated
    slave_command_m: Any  # xc[k], as the master's side sends it
    cancel_estimate_m: Any  # x_hat[k] (0 without cancellation)
    fault: Any  # True once the safe state is latched
    passivity_energy_j: Any  # E[k], the observer's energy (module docstring)
    passivity_damping_ns_per_m: Any  # alpha[k], the passivity controller's added damping (0 without it)


@dataclass(slots=True)
class ControllerState:
    """Everything a controller remembers between ticks (the only mutable part): floats for a
    :class:`Controller`, arrays over the batch for a :class:`BatchController`."""

    tick: int
    xm_prev: Any  # xm[k-1] (the backward difference's); None before the first tick
    e_prev: Any  # the slave's tracking error e[k-1]
    fifo: list  # the last d master commands, oldest first
    force_z: list  # transposed-direct-form-II delay lines of K_lam, G_hat, K_mu
    cancel_z: list
    command_z: list
    force_channel: list  # the last D force readings on their way to the master's side, oldest first
    command_channel: list  # the last D position commands on their way to the slave's side
    energy_j: Any  # E[k-1], the passivity observer's energy
    dissipated_j: Any  # the passivity controller's dissipation so far
    fault: Any  # latched safe state
    fault_tick: Any  # tick at which the fault latched (-1: never)
    saturated_ticks: Any  # how many ticks the master command was clipped


@dataclass(frozen=True, slots=True)
class _Law:
    """The coefficients the law reads each tick: one controller's floats, or a batch's arrays."""

    lam: Any
    mu: Any
    kp: Any
    kd_fs: Any
    damping_fs: Any
    limit: Any
    slave_limit: Any
    position_range: Any
    force_range: Any
    force: Any  # K_lam (b, a as a NormalisedFilter's); None: the identity
    command: Any  # K_mu
    cancel: Any  # G_hat; None: no cancellation
    cancelling: Any  # which elements of a batch cancel (the others run the zero filter); None: all or none
    passive: Any  # the passivity controller is on (per element for a batch)
    any_passive: bool
    delay: int  # d
    comm: int  # D
    rate_hz: float
    period_s: float
    ops: Elementwise
    zero: Any  # 0.0, or zeros over the batch


def _law_of(p: ControllerParams) -> _Law:
    return _Law(lam=p.lam, mu=p.mu, kp=p.kp, kd_fs=p.kd_fs, damping_fs=p.damping_fs, limit=p.force_limit_n,
                slave_limit=p.slave_force_limit_n, position_range=p.position_range_m, force_range=p.force_range_n,
                force=None if p.force_filter.is_identity else p.force_filter,
                command=None if p.command_filter.is_identity else p.command_filter, cancel=p.cancel_filter,
                cancelling=None, passive=p.compensation.passivity, any_passive=p.compensation.passivity,
                delay=p.delay_samples, comm=p.comm_delay_samples, rate_hz=p.rate_hz, period_s=1.0 / p.rate_hz,
                ops=FLOATS, zero=0.0)


@dataclass(frozen=True)
class _StackedFilter:
    """Per-element filters as one: b[i] and a[i] are arrays over the batch."""

    b: tuple[np.ndarray, ...]
    a: tuple[np.ndarray, ...]


def _stacked(filters: Sequence[NormalisedFilter]) -> _StackedFilter:
    """Each filter zero-padded to the batch's highest order (a TDF2 step of the padded filter is the
    same)."""
    n = max(len(f.b) for f in filters)
    B = np.zeros((n, len(filters)))
    A = np.zeros((n, len(filters)))
    for j, f in enumerate(filters):
        B[: len(f.b), j] = f.b
        A[: len(f.a), j] = f.a
    return _StackedFilter(tuple(B[i].copy() for i in range(n)), tuple(A[i].copy() for i in range(n)))


def _batch_law_of(params: Sequence[ControllerParams]) -> _Law:
    def column(name):
        return np.array([getattr(p, name) for p in params], dtype=float)

    passive = np.array([p.compensation.passivity for p in params])
    cancelling = np.array([p.cancel_filter is not None for p in params])
    has_cancel = bool(cancelling.any())
    p0 = params[0]
    return _Law(lam=column("lam"), mu=column("mu"), kp=column("kp"), kd_fs=column("kd_fs"),
                damping_fs=column("damping_fs"), limit=column("force_limit_n"),
                slave_limit=column("slave_force_limit_n"), position_range=column("position_range_m"),
                force_range=column("force_range_n"), force=_stacked([p.force_filter for p in params]),
                command=_stacked([p.command_filter for p in params]),
                cancel=_stacked([p.cancel_filter or ZERO for p in params]) if has_cancel else None,
                cancelling=None if cancelling.all() or not has_cancel else cancelling, passive=passive,
                any_passive=bool(passive.any()), delay=p0.delay_samples,
                comm=p0.comm_delay_samples, rate_hz=p0.rate_hz, period_s=1.0 / p0.rate_hz, ops=ARRAYS,
                zero=np.zeros(len(params)))


def _rest_state(law: _Law, orders: tuple[int, int, int], *, fault, fault_tick, count) -> ControllerState:
    """At rest: zero filter states (K_lam, G_hat, K_mu of these orders), delay lines and energy."""
    z = law.zero
    force_order, cancel_order, command_order = orders
    return ControllerState(tick=0, xm_prev=None, e_prev=None, fifo=[z] * law.delay, force_z=[z] * force_order,
                           cancel_z=[z] * cancel_order, command_z=[z] * command_order, force_channel=[],
                           command_channel=[], energy_j=z, dissipated_j=z, fault=fault, fault_tick=fault_tick,
                           saturated_ticks=count)


def _latch_faults(law: _Law, st: ControllerState, ok) -> Any:
    """Latch the safe state of every controller whose readings are not ``ok``; return which are live."""
    ops = law.ops
    fresh = (ok | st.fault) ^ True  # a bad reading, not yet latched
    if ops.any(fresh):
        st.fault_tick = ops.where(fresh, st.tick, st.fault_tick)
        st.fault = st.fault | fresh
    return st.fault ^ True


def _passivity(law: _Law, st: ControllerState, F, v) -> tuple[Any, Any]:
    """The observer's energy and the controller's command (module docstring); (Ff_cmd, alpha)."""
    ops, T = law.ops, law.period_s
    W = st.energy_j - T * F * v
    D = ops.where((W < 0) & law.passive, -W, 0.0)
    alpha = D / (T * v * v + (D == 0))  # 0 where the controller adds nothing (v may be 0 there)
    damped = F - alpha * v
    out = ops.clip(damped, law.limit)
    E = ops.where(out != damped, st.energy_j - T * out * v, W + D)
    st.energy_j = ops.where(law.passive, E, W)
    out = ops.where(law.passive, out, F)
    st.dissipated_j = st.dissipated_j + T * (F - out) * v
    return out, alpha


_new_commands = tuple.__new__  # Commands(...) without NamedTuple's keyword handling: a third of the time


def _step(law: _Law, st: ControllerState, xm, xs, fs_n) -> Commands:
    """One tick of the law (module docstring) for one controller (floats) or a batch (arrays)."""
    ops, pr = law.ops, law.position_range
    ok = (abs(xm) <= pr) & (abs(xs) <= pr) & (abs(fs_n) <= law.force_range)  # False for NaN
    partly = False
    if not ops.all(ok) or ops.any(st.fault):
        live = _latch_faults(law, st, ok)
        if not ops.any(live):
            st.tick += 1
            z = law.zero
            return _new_commands(Commands, (z, z, z, z, st.fault, st.energy_j, z))
        partly = True  # some controllers of a batch are in the safe state: sanitised inputs keep them
        xm, xs, fs_n = ops.where(live, xm, 0.0), ops.where(live, xs, 0.0), ops.where(live, fs_n, 0.0)  # finite
    st.tick += 1
    first = st.xm_prev is None
    xm_prev = xm if first else st.xm_prev
    if law.comm:
        if first:
            st.force_channel = [fs_n] * law.comm  # at rest before the first tick
        st.force_channel.append(fs_n)
        fs_n = st.force_channel.pop(0)
    ff = law.force
    y = fs_n if ff is None else tdf2_step(ff.b, ff.a, st.force_z, fs_n)
    F = -law.lam * y - law.damping_fs * (xm - xm_prev)
    sat = abs(F) > law.limit
    if partly:
        sat = sat & live  # a faulted controller commands zero: it is never clipped
    if ops.any(sat):
        st.saturated_ticks = st.saturated_ticks + sat
        F = ops.clip(F, law.limit)
    if partly:
        F = ops.where(live, F, 0.0)
    v = (xm - xm_prev) * law.rate_hz
    if law.any_passive:
        F, alpha = _passivity(law, st, F, v)
    else:  # the observer alone
        st.energy_j = st.energy_j - law.period_s * F * v
        alpha = law.zero
    if law.delay:
        applied = st.fifo.pop(0)
        st.fifo.append(F)
    else:
        applied = F
    cf = law.cancel
    xhat = law.zero if cf is None else tdf2_step(cf.b, cf.a, st.cancel_z, applied)
    if law.cancelling is not None:  # the zero filter's -0.0 would be a zero of another sign than 0.0
        xhat = ops.where(law.cancelling, xhat, 0.0)
    xc = law.mu * (xm - xhat)
    mf = law.command
    if mf is not None:
        xc = tdf2_step(mf.b, mf.a, st.command_z, xc)
    sent = xc
    if law.comm:
        if first:
            st.command_channel = [xc] * law.comm
        st.command_channel.append(xc)
        xc = st.command_channel.pop(0)
    e = xc - xs
    e_prev = e if st.e_prev is None else st.e_prev
    u = law.kp * e + law.kd_fs * (e - e_prev)
    if ops.any(abs(u) > law.slave_limit):
        u = ops.clip(u, law.slave_limit)
    st.xm_prev, st.e_prev = xm, e
    if partly:
        u, sent, xhat, alpha = (ops.where(live, x, 0.0) for x in (u, sent, xhat, alpha))
    return _new_commands(Commands, (F, u, sent, xhat, st.fault, st.energy_j, alpha))


class Controller:
    """The position-force controller of one teleoperator, on Python floats (module docstring).

    Parameters
    ----------
    params : ControllerParams

    Notes
    -----
    One :meth:`step` costs a few microseconds in CPython: every number it needs is unpacked from
    ``params`` once, when the controller is made.

    Examples
    --------
    >>> from sysid.teleoperation.controller import Controller
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> ctrl = Controller.from_testbed(DEFAULT_TESTBED, lam=4.0)
    >>> cmd = ctrl.step((0.001, 0.001, 0.5))  # xm [m], xs [m], Fs [N]
    >>> cmd.master_force_n  # -lam Fs (no filter, no damping)
    -2.0
    >>> ctrl.step((float("nan"), 0.001, 0.5)).fault  # a broken encoder: motors off
    True
    >>> ctrl.state.fault_tick
    1
    """

    def __init__(self, params: ControllerParams):
        if not isinstance(params, ControllerParams):
            raise ParameterError(f"Controller needs ControllerParams (got {type(params).__name__})")
        self.params = params
        self._law = _law_of(params)
        self.reset()

    @classmethod
    def from_testbed(cls, testbed: Testbed, *, lam: float, mu: float = 1.0, compensation: Compensation = STANDARD,
                     **options) -> Controller:
        """A controller with the testbed's loop and servo settings (:meth:`ControllerParams.from_testbed`)."""
        return cls(ControllerParams.from_testbed(testbed, lam=lam, mu=mu, compensation=compensation, **options))

    def reset(self) -> None:
        """Back to rest: zero filter states, delay lines and observed energy, no fault."""
        p = self.params
        orders = (p.force_filter.order, p.cancel_filter.order if p.cancel_filter is not None else 0,
                  p.command_filter.order)
        self.state = _rest_state(self._law, orders, fault=False, fault_tick=-1, count=0)

    def step(self, measurements: tuple[float, float, float]) -> Commands:
        """One servo tick: read (xm [m], xs [m], Fs [N]), return the commands (module docstring)."""
        xm, xs, fs_n = measurements
        return _step(self._law, self.state, float(xm), float(xs), float(fs_n))


class BatchController:
    """Several controllers ticking together, on numpy arrays: element i runs ``params[i]``.

    Parameters
    ----------
    params : sequence of ControllerParams
        One per element; they share the servo rate and the delays (one tick, one set of delay lines).

    Notes
    -----
    Element i runs the law of ``Controller(params[i])`` on its element of the arrays, so the two
    agree bit for bit for the same inputs. An element without cancellation runs the zero filter; a
    lower order filter is zero-padded to the batch's highest order. A latched fault zeroes that
    element's commands and stops its saturation count, as in :class:`Controller`; its filters keep
    running on zero inputs (so they stay finite).
    """

    def __init__(self, params: Sequence[ControllerParams]):
        params = tuple(params)
        if not params or not all(isinstance(p, ControllerParams) for p in params):
            raise ParameterError("BatchController needs a non-empty sequence of ControllerParams")
        for name in ("rate_hz", "delay_samples", "comm_delay_samples"):
            values = {getattr(p, name) for p in params}
            if len(values) > 1:
                raise ParameterError(f"the controllers of one batch share {name}; got {sorted(values)}")
        self.params = params
        self.n = len(params)
        self._law = _batch_law_of(params)
        self.reset()

    def reset(self) -> None:
        """Back to rest: zero filter states, delay lines and observed energy, no fault."""
        law, n = self._law, self.n
        orders = (len(law.force.a) - 1, len(law.cancel.a) - 1 if law.cancel is not None else 0,
                  len(law.command.a) - 1)
        self.state = _rest_state(law, orders, fault=np.zeros(n, dtype=bool), fault_tick=np.full(n, -1),
                                 count=np.zeros(n, dtype=int))

    def step(self, measurements: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Commands:
        """One servo tick of every element: (xm, xs, Fs) arrays of the batch's size in, commands out."""
        xm, xs, fs_n = (np.asarray(v, dtype=float) for v in measurements)
        return _step(self._law, self.state, xm, xs, fs_n)
