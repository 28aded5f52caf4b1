"""The N-axis teleoperator in closed loop: the coupled master, the N-axis slave on the oblique wall, the controller.

The one-axis loop of :mod:`sysid.teleoperation.simulate` with every signal a vector of the N axes,
run as a batch (every gain and compensator of a sweep at once, one row per run; a single run is a
batch of one):

* plant: the coupled master with its hands and drive chains (:func:`~sysid.teleoperation.coupled_plant.master_plant`,
  exact ZOH, the hands' anchors held at the middle of each period) and the slave, advanced
  exactly in its contact mode, a period in which contact is made or lost redone in ``substeps``
  sub-steps (:func:`~sysid.teleoperation.coupled_plant.slave_modes`), as the one-axis plant;
* sensors at kT: each motor encoder and slave encoder quantised, the force sensor's N components
  n Fc plus white noise per axis; actuators: each master command through the DAC (quantised,
  clipped at the force limit), white actuator noise per motor; both commands act
  ``loop.delay_samples`` ticks after the readings they were computed from;
* controller, per axis as the one-axis law (:mod:`sysid.teleoperation.controller`) with the filter
  coupling the axes::

      F[k]     = sat( -lam F_s[k - D] )                       each axis clipped at its limit
      x_hat[k] = G_hat(z) F_applied[k]                        the N x N filter, or its diagonal
      x_c[k]   = mu (x_m[k] - x_hat[k])
      u[k]     = sat( kp e[k] + kd fs (e[k] - e[k-1]) ),  e[k] = x_c[k - D] - x_s[k]

  the filter a :class:`sysid.state_space.DiscreteStateSpace` stepped y = C x, x <- A x + B F
  (the prediction read before the tick's force acts).

The hand's intended path is the one-axis contact scenario (:mod:`sysid.teleoperation.scenarios`)
along the wall's normal: the anchor of every axis moves as s(t) n / mu, s(t) the scenario's path.

:meth:`AxesTrace.normal_trace` projects a batch onto the normal, a one-axis
:class:`sysid.trace.Trace` (the slave's position along n, the largest motor force of the N), so that
the one-axis stability criterion (:func:`sysid.teleoperation.criterion.contact_stable`) judges it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sysid.coupled_testbed import CoupledTestbed
from sysid.errors import ParameterError
from sysid.state_space import DiscreteStateSpace
from sysid.teleoperation.coupled_plant import SlaveModes, master_plant, slave_modes
from sysid.teleoperation.elementwise import ARRAYS
from sysid.teleoperation.scenarios import DEFAULT_CONTACT, ContactScenario
from sysid.trace import Trace

__all__ = ["AXES_COMPENSATORS", "DEFAULT_AXES_OPTIONS", "AxesCompensation", "AxesOptions", "AxesTrace",
           "simulate_axes"]

# The compensators of an N-axis loop: none, the coupled filter, its diagonal alone.
AXES_COMPENSATORS = ("standard", "cancellation", "per-axis")


@dataclass(frozen=True, eq=False)
class AxesCompensation:
    """What an N-axis controller adds to the standard loop: a cancellation filter G_hat(z) (N inputs,
    N outputs, at the loop rate), or None for the standard loop."""

    cancel: DiscreteStateSpace | None = None


@dataclass(frozen=True)
class AxesOptions:
    """How :func:`simulate_axes` runs: the position scale, the wall's kind (``bilateral``: it pulls
    too, the linear plant of the prediction), the runs' names and the contact sub-steps."""

    mu: float = 1.0
    bilateral: bool = False
    names: tuple[str, ...] | None = None
    substeps: int = 8


DEFAULT_AXES_OPTIONS = AxesOptions()


@dataclass(frozen=True)
class AxesTrace:
    """A batch of N-axis runs: per run (rows) and tick (columns), and per axis where it says (runs, n, N)."""

    time_s: np.ndarray
    lam: np.ndarray
    names: tuple[str, ...]
    normal_position_m: np.ndarray  # n . x_s, the slave along the wall's normal (runs, n)
    peak_force_n: np.ndarray  # the largest |motor force| of the N axes (runs, n)
    contact_force_n: np.ndarray  # Fc (runs, n)
    slave_position_m: np.ndarray  # (runs, n, N)
    master_position_m: np.ndarray  # (runs, n, N)
    saturated_ticks: np.ndarray  # (runs,) ticks with a master command clipped on some axis
    wall_m: float
    hold_start_s: float
    rate_hz: float
    force_limit_n: float

    def normal_trace(self) -> Trace:
        """The batch seen along the wall's normal, as the one-axis criterion reads a trace (the N-axis
        controller has no safe state: no run is faulted)."""
        runs = self.lam.size
        fault = np.zeros(runs, dtype=bool)
        return Trace(time_s=self.time_s,
                     signals={"slave_position_m": self.normal_position_m, "feedback_force_n": self.peak_force_n,
                              "contact_force_n": self.contact_force_n},
                     lam=self.lam, names=self.names, fault=fault, fault_tick=np.where(fault, 0, -1),
                     saturated_ticks=self.saturated_ticks, dissipated_j=np.zeros(runs), wall_m=self.wall_m,
                     hold_start_s=self.hold_start_s, rate_hz=self.rate_hz, force_limit_n=self.force_limit_n)


@dataclass(frozen=True, eq=False)
class _Plan:
    """Everything the runs of one :func:`simulate_axes` call need, checked before the first tick."""

    testbed: CoupledTestbed
    lam: np.ndarray  # (runs,)
    groups: tuple  # ((filter system, run indices), ...) for the runs that cancel
    n_ticks: int
    anchor: np.ndarray  # (n, n_states): the anchors' drive of the master over each period
    x0: np.ndarray  # (n_states,) the master at rest on the path
    p0: np.ndarray  # (N,) the slave at rest on the path, relative to the wall
    sensor_noise: np.ndarray  # (n, N)
    actuator_noise: np.ndarray  # (n, N)
    modes: SlaveModes
    options: AxesOptions
    hold_start_s: float


def simulate_axes(testbed: CoupledTestbed, *, lam, compensation: AxesCompensation | Sequence[AxesCompensation],
                  scenario: ContactScenario = DEFAULT_CONTACT, rng: np.random.Generator | None = None,
                  options: AxesOptions = DEFAULT_AXES_OPTIONS) -> AxesTrace:
    """Run a batch of N-axis closed loops on the testbed (module docstring).

    Parameters
    ----------
    testbed : CoupledTestbed
    lam : float or array (runs,)
        Force-feedback gains.
    compensation : AxesCompensation or a sequence of them (runs,)
    scenario : ContactScenario
        The hand's intended path along the wall's normal.
    rng : numpy Generator
        Noise source (required when the testbed has noise); every run sees the same noise.
    options : AxesOptions

    Returns
    -------
    AxesTrace

    Examples
    --------
    >>> import numpy as np
    >>> from sysid.coupled_testbed import bundled_coupled_testbed
    >>> from sysid.teleoperation.coupled_loop import AxesCompensation, simulate_axes
    >>> from sysid.teleoperation.scenarios import ContactScenario
    >>> tb = bundled_coupled_testbed("3-axis").ideal()
    >>> strike = ContactScenario(duration_s=1.2)
    >>> tr = simulate_axes(tb, lam=[1.0, 2.0], compensation=AxesCompensation(), scenario=strike)
    >>> tr.slave_position_m.shape  # runs, ticks at 5 kHz, axes
    (2, 6000, 3)
    >>> bool(tr.contact_force_n[0, -1] > 0)  # pressing on the wall at the end
    True
    """
    return _tick_loop(_plan(testbed, lam, compensation, scenario, rng, options))


def _plan(testbed, lam, compensation, scenario: ContactScenario, rng, options: AxesOptions) -> _Plan:
    scenario.check(for_criterion=False)
    if not (np.isfinite(options.mu) and options.mu > 0):
        raise ParameterError(f"mu={options.mu} must be positive")
    lams = np.atleast_1d(np.asarray(lam, dtype=float))
    comps = [compensation] if isinstance(compensation, AxesCompensation) else list(compensation)
    runs = max(lams.size, len(comps))
    if lams.ndim != 1 or lams.size not in (1, runs) or len(comps) not in (1, runs) or not np.all(lams >= 0):
        raise ParameterError(f"lam ({lams.size}) and compensation ({len(comps)}) must be one each or one per run, "
                             "the gains non-negative")
    lams = np.broadcast_to(lams, (runs,)).copy()
    comps = comps * runs if len(comps) == 1 else comps
    n = testbed.n_axes
    groups: dict[int, tuple[DiscreteStateSpace, list[int]]] = {}
    for i, c in enumerate(comps):
        if c.cancel is not None:
            s = c.cancel
            rate_differs = abs(s.sample_rate_hz - testbed.loop.rate_hz) > 1e-9 * s.sample_rate_hz
            if s.n_inputs != n or s.n_outputs != n or rate_differs:
                raise ParameterError(f"a cancellation filter of {s.n_inputs} inputs at {s.sample_rate_hz:g} Hz on a "
                                     f"{n}-axis loop at {testbed.loop.rate_hz:g} Hz")
            groups.setdefault(id(s), (s, []))[1].append(i)
    noisy = testbed.master.actuator_noise > 0 or testbed.slave.force_sensor_noise > 0
    if noisy and rng is None:
        raise ParameterError("simulate_axes needs an rng for the testbed's sensor and actuator noise")
    fs = testbed.loop.rate_hz
    ticks = int(round(scenario.duration_s * fs))
    anchor, x0, p0 = _path(testbed, scenario, ticks, options.mu)
    # common random numbers: one sequence per axis for every run of the batch
    sensor = testbed.slave.force_sensor_noise * (rng.standard_normal((ticks, n)) if rng is not None else 0.0)
    actuator = testbed.master.actuator_noise * (rng.standard_normal((ticks, n)) if rng is not None else 0.0)
    return _Plan(testbed, lams, tuple((s, np.array(idx)) for s, idx in groups.values()), ticks, anchor, x0, p0,
                 np.broadcast_to(sensor, (ticks, n)), np.broadcast_to(actuator, (ticks, n)),
                 slave_modes(testbed, options.substeps), options, scenario.hold_start_s)


def _path(testbed: CoupledTestbed, scenario: ContactScenario, ticks: int, mu: float):
    """The anchors' drive of the master per period, the master's and the slave's rest on the path."""
    n = testbed.n_axes
    plant = master_plant(testbed)
    T = 1.0 / testbed.loop.rate_hz
    t = np.arange(ticks) * T
    nrm, wall = testbed.normal, testbed.environment.position
    s_mid, v_mid = scenario.path(t + 0.5 * T, wall)
    B_xu, B_vu = plant.B[:, 2 * n:3 * n], plant.B[:, 3 * n:]
    anchor = (np.outer(s_mid / mu, B_xu @ nrm) + np.outer(v_mid / mu, B_vu @ nrm))
    s0 = float(scenario.path(np.zeros(1), wall)[0][0])
    x0 = np.zeros(plant.n_states)
    x0[:2 * n] = np.concatenate([nrm, nrm]) * s0 / mu  # motors and handle at the anchor, at rest
    return anchor, x0, (s0 - wall) * nrm


@dataclass
class _State:
    """What the controller and the plant carry from tick to tick (arrays over the batch)."""

    x: np.ndarray  # (runs, n_states) the master
    p: np.ndarray  # (runs, N) the slave, relative to the wall
    v: np.ndarray
    contact: np.ndarray  # (runs,)
    fc: np.ndarray  # (runs,) the contact force
    filters: list  # per group, (runs_g, n_g) filter states
    fifo: list  # the controller's last d commands (applied forces)
    ring_f: list  # the hardware's delay lines of the commands
    ring_u: list
    force_channel: list  # communication delay lines
    command_channel: list
    saturated: np.ndarray  # (runs,) ticks with a command clipped
    e_prev: np.ndarray | None = None


def _tick_loop(plan: _Plan) -> AxesTrace:
    tb, o = plan.testbed, plan.options
    n, runs, ticks = tb.n_axes, plan.lam.size, plan.n_ticks
    plant = master_plant(tb)
    A_t, Bc_t, Bn_t = plant.A.T.copy(), plant.B[:, :n].T.copy(), plant.B[:, n:2 * n].T.copy()
    Cm_t = plant.C[:n].T.copy()
    d, D = tb.loop.delay_samples, tb.loop.comm_delay_samples
    zero = np.zeros((runs, n))
    st = _State(x=np.tile(plan.x0, (runs, 1)), p=np.tile(plan.p0, (runs, 1)), v=zero.copy(),
                contact=np.full(runs, o.bilateral), fc=np.zeros(runs),
                filters=[np.zeros((idx.size, s.n_states)) for s, idx in plan.groups],
                fifo=[zero] * d, ring_f=[zero] * d, ring_u=[zero] * d, force_channel=[], command_channel=[],
                saturated=np.zeros(runs, dtype=int))
    if o.bilateral:
        st.fc = _contact_force(tb, st.p, st.v)
    rec = {k: np.empty((runs, ticks)) for k in ("normal", "peak", "fc")}
    xs_rec, xm_rec = np.empty((runs, ticks, n)), np.empty((runs, ticks, n))
    nrm, wall = tb.normal, tb.environment.position
    for k in range(ticks):
        fs_n = st.fc[:, None] * nrm + plan.sensor_noise[k]
        xm = st.x @ Cm_t
        xs = st.p + wall * nrm
        F, u = _law(plan, st, ARRAYS.quantize(xm, tb.master.encoder_resolution),
                    ARRAYS.quantize(xs, tb.slave.encoder_resolution), fs_n, (d, D))
        F_app, u_app = _hardware(st, F, u, d)
        F_act = ARRAYS.clip(ARRAYS.quantize(F_app, tb.master.force_resolution), tb.master.force_limit)
        rec["normal"][:, k], rec["fc"][:, k] = xs @ nrm, st.fc
        rec["peak"][:, k] = np.max(np.abs(F_act + plan.actuator_noise[k]), axis=1)
        xs_rec[:, k], xm_rec[:, k] = xs, xm
        st.x = st.x @ A_t + F_act @ Bc_t + plan.actuator_noise[k] @ Bn_t + plan.anchor[k]
        _slave_step(plan, st, u_app)
    return AxesTrace(time_s=np.arange(ticks) / tb.loop.rate_hz, lam=plan.lam.copy(),
                     names=o.names or ("",) * runs, normal_position_m=rec["normal"], peak_force_n=rec["peak"],
                     contact_force_n=rec["fc"], slave_position_m=xs_rec, master_position_m=xm_rec,
                     saturated_ticks=st.saturated, wall_m=wall, hold_start_s=plan.hold_start_s,
                     rate_hz=tb.loop.rate_hz, force_limit_n=tb.master.force_limit)


def _delayed(line: list, value, ticks: int, first: bool):
    """``value`` in, the value of ``ticks`` ticks ago out (at rest before the first tick: the first value)."""
    if not ticks:
        return value
    if first:
        line[:] = [value] * ticks
    line.append(value)
    return line.pop(0)


def _law(plan: _Plan, st: _State, xm, xs, fs_n, delays: tuple[int, int]):
    """One tick of the controller (module docstring): the master command and the slave servo force."""
    tb = plan.testbed
    d, D = delays
    first = st.e_prev is None
    fs_n = _delayed(st.force_channel, fs_n, D, first)
    F = -plan.lam[:, None] * fs_n
    limit = tb.master.force_limit
    clipped = np.abs(F) > limit
    if clipped.any():
        st.saturated = st.saturated + clipped.any(axis=1)
        F = ARRAYS.clip(F, limit)
    if d:
        applied = st.fifo.pop(0)
        st.fifo.append(F)
    else:
        applied = F
    xhat = np.zeros_like(xm)
    for g, (s, idx) in enumerate(plan.groups):
        z = st.filters[g]
        xhat[idx] = z @ s.C.T
        st.filters[g] = z @ s.A.T + applied[idx] @ s.B.T
    xc = _delayed(st.command_channel, plan.options.mu * (xm - xhat), D, first)
    e = xc - xs
    e_prev = e if first else st.e_prev
    u = tb.slave.kp * e + tb.slave.kd * tb.loop.rate_hz * (e - e_prev)
    st.e_prev = e
    return F, ARRAYS.clip(u, limit)


def _hardware(st: _State, F, u, d: int):
    """The commands of d ticks ago, which the actuators apply this tick."""
    if not d:
        return F, u
    st.ring_f.append(F)
    st.ring_u.append(u)
    return st.ring_f.pop(0), st.ring_u.pop(0)


def _contact_force(tb: CoupledTestbed, p: np.ndarray, v: np.ndarray) -> np.ndarray:
    nrm, e = tb.normal, tb.environment
    return e.stiffness * (p @ nrm) + e.damping * (v @ nrm)


def _in_contact(tb: CoupledTestbed, p: np.ndarray, v: np.ndarray, bilateral: bool) -> np.ndarray:
    if bilateral:
        return np.ones(p.shape[0], dtype=bool)
    return (p @ tb.normal > 0) & (_contact_force(tb, p, v) > 0)


def _slave_step(plan: _Plan, st: _State, u: np.ndarray) -> None:
    """The slave over one period in its contact mode; a period whose mode switched, redone in sub-steps."""
    tb, modes, bil = plan.testbed, plan.modes, plan.options.bilateral
    n = tb.n_axes
    Z = np.hstack([st.p, st.v, u])
    new = np.where(st.contact[:, None], Z @ modes.contact.T, Z @ modes.free.T)
    p1, v1 = new[:, :n], new[:, n:]
    contact = _in_contact(tb, p1, v1, bil)
    switched = np.flatnonzero(contact != st.contact)
    if switched.size:
        Zs = Z[switched]
        for _ in range(modes.substeps):
            c = _in_contact(tb, Zs[:, :n], Zs[:, n:2 * n], bil)
            Zs[:, :2 * n] = np.where(c[:, None], Zs @ modes.contact_sub.T, Zs @ modes.free_sub.T)
        p1[switched], v1[switched] = Zs[:, :n], Zs[:, n:2 * n]
        contact[switched] = _in_contact(tb, p1[switched], v1[switched], bil)
    st.p, st.v, st.contact = p1, v1, contact
    st.fc = np.where(contact, _contact_force(tb, p1, v1), 0.0)
