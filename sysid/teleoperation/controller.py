"""The position-force teleoperation controller (paper Fig. 3, 4 and 6), one servo tick at a time.

Three objects, one job each:

* :class:`ControllerParams` -- the gains, limits and compensation of one controller, frozen and
  checked once (the compensation's filters normalised to a[0] = 1, equal lengths, poles inside
  the unit circle).
* :class:`Controller` -- what a user calls from a real-time loop: ``step(measurements) ->
  commands`` on Python floats, with all of its state explicit in :attr:`Controller.state` (copy it,
  inspect it, :meth:`Controller.reset` it).
* :class:`BatchController` -- the same arithmetic on numpy arrays, one element per
  :class:`ControllerParams` of a batch (e.g. every gain and compensator of a sweep), for the
  simulator. For the same inputs it returns exactly what the scalar controllers return.

Timing (the conventions of :mod:`sysid.teleoperation.internal_loop`)
--------------------------------------------------------------------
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

``sat`` clips at the device's force limit. On the first tick xm[k-1] = xm[k] and e[k-1] = e[k] (no
velocity yet). The filters run as transposed direct form II (:func:`sysid.sampled.tdf2_step`).
Compensators only choose which of K_lam, K_mu, G_hat and b_d are active: see
:func:`sysid.teleoperation.compensators.compensation_for`.

Safety: a NaN, an infinity or an impossible sensor value (an encoder beyond ``position_range_m``
or a force beyond ``force_range_n``) latches a fault: from that tick on both force commands are zero
(the safe state of a haptic device: motors off), the filters are frozen, and the state's
``fault_tick`` records when it happened. ``reset()`` clears it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, cast

import numpy as np

from sysid.errors import ParameterError
from sysid.sampled import check_stable, tdf2_step
from sysid.teleoperation.compensators import STANDARD, Compensation
from sysid.testbed import Testbed

# tdf2_step on the batch: coefficients, state and input are arrays over the batch, and the same
# operations run element by element.
_batch_tdf2_step = cast(Callable[..., np.ndarray], tdf2_step)

__all__ = [
    "Controller",
    "BatchController",
    "ControllerParams",
    "NormalisedFilter",
    "Measurements",
    "Commands",
    "BatchCommands",
    "ControllerState",
    "BatchState",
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
        d = _check_number("delay_samples", self.delay_samples, positive=False)
        if isinstance(self.delay_samples, bool) or not d.is_integer() or d > MAX_DELAY_SAMPLES:
            raise ParameterError(f"delay_samples={self.delay_samples!r} must be a whole number of samples, "
                                 f"0 to {MAX_DELAY_SAMPLES}")
        put("delay_samples", int(d))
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
        """The testbed's loop rate, delay, slave servo gains and force limit (both motors are the
        same kind of joystick, so the slave's limit is the master's); ``options`` are the sensor
        ranges."""
        return cls(
            rate_hz=testbed.loop.rate_hz,
            delay_samples=testbed.loop.delay_samples,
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
    """What the controller returns at tick k (applied by the hardware ``delay_samples`` later)."""

    master_force_n: float  # Ff_cmd[k], saturated
    slave_force_n: float  # u[k], saturated
    slave_command_m: float  # xc[k]
    cancel_estimate_m: float  # x_hat[k] (0 without cancellation)
    fault: bool  # True once the safe state is latched


class BatchCommands(NamedTuple):
    """:class:`Commands` of a batch: one array element per controller."""

    master_force_n: np.ndarray
    slave_force_n: np.ndarray
    slave_command_m: np.ndarray
    cancel_estimate_m: np.ndarray
    fault: np.ndarray  # bool


@dataclass(slots=True)
class ControllerState:
    """Everything a :class:`Controller` remembers between ticks (the only mutable part)."""

    tick: int
    xm_prev: float | None  # xm[k-1] (local damping's backward difference); None before the first tick
    e_prev: float | None  # the slave's tracking error e[k-1]
    fifo: list[float]  # the last d master commands, oldest first
    force_z: list[float]  # transposed-direct-form-II delay lines of K_lam, G_hat, K_mu
    cancel_z: list[float]
    command_z: list[float]
    fault: bool  # latched safe state
    fault_tick: int  # tick at which the fault latched (-1: never)
    saturated_ticks: int  # how many ticks the master command was clipped


@dataclass(slots=True)
class BatchState:
    """:class:`ControllerState` of a :class:`BatchController`: arrays over the batch."""

    tick: int
    xm_prev: np.ndarray | None
    e_prev: np.ndarray | None
    fifo: list[np.ndarray]
    force_z: list[np.ndarray]
    cancel_z: list[np.ndarray]
    command_z: list[np.ndarray]
    fault: np.ndarray
    fault_tick: np.ndarray
    saturated_ticks: np.ndarray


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
        p = params
        self._lam, self._mu, self._kp, self._kd_fs = p.lam, p.mu, p.kp, p.kd_fs
        self._damping_fs, self._delay = p.damping_fs, p.delay_samples
        self._limit, self._slave_limit = p.force_limit_n, p.slave_force_limit_n
        self._position_range, self._force_range = p.position_range_m, p.force_range_n
        self._force = None if p.force_filter.is_identity else p.force_filter
        self._command = None if p.command_filter.is_identity else p.command_filter
        self._cancel = p.cancel_filter
        self.reset()

    @classmethod
    def from_testbed(cls, testbed: Testbed, *, lam: float, mu: float = 1.0, compensation: Compensation = STANDARD,
                     **options) -> Controller:
        """A controller with the testbed's loop and servo settings (:meth:`ControllerParams.from_testbed`)."""
        return cls(ControllerParams.from_testbed(testbed, lam=lam, mu=mu, compensation=compensation, **options))

    def reset(self) -> None:
        """Back to rest: zero filter states and delay line, no fault."""
        p = self.params
        self.state = ControllerState(
            tick=0,
            xm_prev=None,
            e_prev=None,
            fifo=[0.0] * p.delay_samples,
            force_z=[0.0] * p.force_filter.order,
            cancel_z=[0.0] * (p.cancel_filter.order if p.cancel_filter is not None else 0),
            command_z=[0.0] * p.command_filter.order,
            fault=False,
            fault_tick=-1,
            saturated_ticks=0,
        )

    def step(self, measurements: tuple[float, float, float]) -> Commands:
        """One servo tick: read (xm [m], xs [m], Fs [N]), return the commands (module docstring)."""
        xm, xs, fs_n = measurements
        st = self.state
        pr, fr = self._position_range, self._force_range
        if st.fault or not (abs(xm) <= pr and abs(xs) <= pr and abs(fs_n) <= fr):
            if not st.fault:
                st.fault, st.fault_tick = True, st.tick
            st.tick += 1
            return Commands(0.0, 0.0, 0.0, 0.0, True)
        xm, xs, fs_n = float(xm), float(xs), float(fs_n)
        xm_prev = xm if st.xm_prev is None else st.xm_prev
        ff = self._force
        y = fs_n if ff is None else tdf2_step(ff.b, ff.a, st.force_z, fs_n)
        F = -self._lam * y - self._damping_fs * (xm - xm_prev)
        lim = self._limit
        if F > lim or F < -lim:
            F = lim if F > 0 else -lim
            st.saturated_ticks += 1
        if self._delay:
            applied = st.fifo.pop(0)
            st.fifo.append(F)
        else:
            applied = F
        cf = self._cancel
        xhat = 0.0 if cf is None else tdf2_step(cf.b, cf.a, st.cancel_z, applied)
        mf = self._command
        xc = self._mu * (xm - xhat)
        if mf is not None:
            xc = tdf2_step(mf.b, mf.a, st.command_z, xc)
        e = xc - xs
        e_prev = e if st.e_prev is None else st.e_prev
        u = self._kp * e + self._kd_fs * (e - e_prev)
        slim = self._slave_limit
        if u > slim or u < -slim:
            u = slim if u > 0 else -slim
        st.xm_prev, st.e_prev = xm, e
        st.tick += 1
        return Commands(F, u, xc, xhat, False)


def _stacked(filters: Sequence[NormalisedFilter]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per-element filters -> (b, a) whose i-th entries are arrays over the batch, each filter
    zero-padded to the batch's highest order (a TDF2 step of the padded filter is the same)."""
    n = max(len(f.b) for f in filters)
    B = np.zeros((n, len(filters)))
    A = np.zeros((n, len(filters)))
    for j, f in enumerate(filters):
        B[: len(f.b), j] = f.b
        A[: len(f.a), j] = f.a
    return [B[i].copy() for i in range(n)], [A[i].copy() for i in range(n)]


class BatchController:
    """Several controllers ticking together, on numpy arrays: element i runs ``params[i]``.

    Parameters
    ----------
    params : sequence of ControllerParams
        One per element; they share the servo rate and the delay (one tick, one delay line).

    Notes
    -----
    Element i does the arithmetic of ``Controller(params[i])``, operation for operation, so the two
    agree exactly for the same inputs. An element without cancellation runs the zero filter; a lower
    order filter is zero-padded to the batch's highest order. A latched fault zeroes that element's
    force commands and stops its saturation count, as in :class:`Controller`; its filters keep
    running on zero inputs (so they stay finite), so its ``slave_command_m`` and
    ``cancel_estimate_m`` decay instead of being zero.
    """

    def __init__(self, params: Sequence[ControllerParams]):
        params = tuple(params)
        if not params or not all(isinstance(p, ControllerParams) for p in params):
            raise ParameterError("BatchController needs a non-empty sequence of ControllerParams")
        for name in ("rate_hz", "delay_samples"):
            values = {getattr(p, name) for p in params}
            if len(values) > 1:
                raise ParameterError(f"the controllers of one batch share {name}; got {sorted(values)}")
        self.params = params
        self.n = len(params)
        self._delay = params[0].delay_samples

        def column(name):
            return np.array([getattr(p, name) for p in params], dtype=float)

        self.lam = column("lam")
        self._mu, self._kp = column("mu"), column("kp")
        self._kd_fs, self._damping_fs = column("kd_fs"), column("damping_fs")
        self._limit, self._slave_limit = column("force_limit_n"), column("slave_force_limit_n")
        self._position_range, self._force_range = column("position_range_m"), column("force_range_n")
        self._force = _stacked([p.force_filter for p in params])
        self._command = _stacked([p.command_filter for p in params])
        self._has_cancel = any(p.cancel_filter is not None for p in params)
        self._cancel = _stacked([ZERO if p.cancel_filter is None else p.cancel_filter for p in params])
        self.reset()

    def reset(self) -> None:
        """Back to rest: zero filter states and delay lines, no fault."""
        n = self.n

        def zeros(count):
            return [np.zeros(n) for _ in range(count)]

        self.state = BatchState(
            tick=0,
            xm_prev=None,
            e_prev=None,
            fifo=zeros(self._delay),
            force_z=zeros(len(self._force[0]) - 1),
            cancel_z=zeros(len(self._cancel[0]) - 1),
            command_z=zeros(len(self._command[0]) - 1),
            fault=np.zeros(n, dtype=bool),
            fault_tick=np.full(n, -1),
            saturated_ticks=np.zeros(n, dtype=int),
        )

    def step(self, measurements: tuple[np.ndarray, np.ndarray, np.ndarray]) -> BatchCommands:
        """One servo tick of every element: (xm, xs, Fs) arrays of the batch's size in, commands out."""
        xm, xs, fs_n = (np.asarray(v, dtype=float) for v in measurements)
        st = self.state
        pr = self._position_range
        ok = (np.abs(xm) <= pr) & (np.abs(xs) <= pr) & (np.abs(fs_n) <= self._force_range)
        new_fault = ~ok & ~st.fault
        if new_fault.any():
            st.fault_tick = np.where(new_fault, st.tick, st.fault_tick)
            st.fault = st.fault | new_fault
        live = ~st.fault
        all_live = bool(live.all())
        if not all_live:  # sanitised inputs keep the frozen filters finite; outputs are zeroed below
            xm = np.where(live, xm, 0.0)
            xs = np.where(live, xs, 0.0)
            fs_n = np.where(live, fs_n, 0.0)
        xm_prev = xm if st.xm_prev is None else st.xm_prev
        lim = self._limit
        F = (-self.lam * _batch_tdf2_step(self._force[0], self._force[1], st.force_z, fs_n)
             - self._damping_fs * (xm - xm_prev))
        sat = np.abs(F) > lim
        if not all_live:
            sat &= live  # a faulted element commands zero: it is never clipped
        if sat.any():
            st.saturated_ticks = st.saturated_ticks + sat
            F = np.minimum(np.maximum(F, -lim), lim)  # np.clip's values, without its overhead
        if not all_live:
            F = np.where(live, F, 0.0)
        if self._delay:
            applied = st.fifo.pop(0)
            st.fifo.append(F)
        else:
            applied = F
        if self._has_cancel:
            xhat = _batch_tdf2_step(self._cancel[0], self._cancel[1], st.cancel_z, applied)
        else:
            xhat = np.zeros(self.n)
        xc = _batch_tdf2_step(self._command[0], self._command[1], st.command_z, self._mu * (xm - xhat))
        e = xc - xs
        e_prev = e if st.e_prev is None else st.e_prev
        slim = self._slave_limit
        u = np.minimum(np.maximum(self._kp * e + self._kd_fs * (e - e_prev), -slim), slim)
        if not all_live:
            u = np.where(live, u, 0.0)
        st.xm_prev, st.e_prev = xm, e
        st.tick += 1
        return BatchCommands(F, u, xc, xhat, st.fault.copy())
