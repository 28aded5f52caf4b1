"""The teleoperator in closed loop: master with the hand, PD-servoed slave, unilateral wall, controller.

Plant (integrated exactly between servo ticks)
-----------------------------------------------
* Master with the hand: state [xm, vm, xh, vh], inputs [Ff, xu, vu] (:meth:`FullModel.state_space`).
  Over each period T the motor force is held (ZOH) and the hand's anchor (the user's intended
  path) is held at its value at the middle of the period (second-order accurate for a smooth path),
  so x[k+1] = Ad x[k] + Bd u[k] with (Ad, Bd) = the exact ZOH matrices (one matrix exponential).
* The master's drive chain (a testbed with ``sensor.latency_s`` tau or ``drive.pole_hz`` p,
  :meth:`~sysid.testbed.Testbed.drive_chain`): the held motor force command reaches the motor
  delayed by tau and through D(s) = 1/(1 + s/(2 pi p)), as a real rig's amplifier and latency put
  them in the internal loop and as the exported cancellation filter models them. The master's state
  gains the drive's force, and a period is two exact ZOH sub-steps when tau is a fraction of a period
  (:func:`sysid.teleoperation.plant.drive_chain`), so the sampled master is exactly the ZOH response
  of e^{-s tau} Gf(s) D(s). The saturation (``master.force_limit``, or the drive's smaller
  ``drive.saturation``) clips the command, before the chain; the actuator noise acts at the motor,
  after it. The latency is put on the drive whichever side of the device it was measured on: in
  the loop force command -> encoder both are the same delay in Gf, and a fit cannot tell them apart.
* Slave: a mass ms driven by its servo force u (held) and, when it presses on the wall, by the
  contact force Fc = ke p + be v (p = xs - x_wall > 0, and only while Fc > 0: the wall pushes, never
  pulls). Each contact mode (free, in contact) is linear and advanced with its own exact ZOH matrices
  (:mod:`sysid.teleoperation.plant`). The mode is chosen at the start of the period; if the state at
  the end of the period disagrees with that mode (contact made or lost within the period), that
  period is redone with ``substeps`` (default 8) exact sub-steps, choosing the mode at the start of
  each (the switching instant is then resolved to T/8 = 25 us: at a 30 mm/s strike, under 1 um of
  penetration).
* Sensors at each tick k (sampled at kT): the encoders are quantised to their resolution, the force
  sensor reads Fc(kT) plus white noise. Actuators: the master command passes the DAC (quantised to
  ``force_resolution``, clipped at ``force_limit``) and gains white actuator noise. Both commands act
  ``loop.delay_samples`` ticks after the measurements they were computed from
  (:mod:`sysid.teleoperation.internal_loop`).

How a run is computed
---------------------
:func:`simulate` checks its arguments and gathers everything the runs need into one frozen plan
(:class:`_Plan`: the discretised plant, the path, the noise sequences, each run's
:class:`~sysid.teleoperation.controller.ControllerParams`, what to record), runs the tick loop, and
packs the recorded signals into a :class:`~sysid.trace.Trace`. Two loops run the same model:

* a batch (e.g. every gain and compensator of a sweep) ticks a
  :class:`~sysid.teleoperation.controller.BatchController` on numpy arrays, one element per run:
  the Python loop runs over ticks only (about 50 us per tick, nearly whatever the batch's size);
* a single run ticks on Python floats (about 2.5 us per tick), with the arithmetic of
  :meth:`Controller.step <sysid.teleoperation.controller.Controller.step>` written out in the loop
  operation for operation, so that its trace is bit-identical to a loop that calls ``step`` each
  tick (``tests/teleoperation/test_simulate.py`` holds that loop and checks it).

The plant's ZOH matrices and the path are memoised per (testbed, scenario, rate, mu): a sweep, the
transparency runs and repeated single runs compute them once.

The user's intended path (:mod:`sysid.teleoperation.scenarios`)
---------------------------------------------------------------
The hand's anchor starts ``start_gap_m`` (in slave coordinates) before the wall, accelerates to
``approach_speed_m_s`` (raised-cosine velocity ramp of ``ramp_s``), strikes the wall, and stops
``press_depth_m`` beyond it (press), then holds until ``duration_s``. The master, hand and slave
start at rest on the path. ``TrackingScenario`` is a free-space sinusoid for transparency.

The stability criterion is in :mod:`sysid.teleoperation.criterion`, the sweeps of stable gains and
the transparency figures built on these runs in :mod:`sysid.teleoperation.gain_sweep`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sysid.errors import ParameterError
from sysid.sampled import tdf2_step, zoh_matrices
from sysid.teleoperation.compensators import STANDARD, Compensation
from sysid.teleoperation.controller import BatchController, ControllerParams
from sysid.teleoperation.plant import (
    DriveChain,
    advance_slave,
    always_contact,
    drive_chain,
    quantize,
    slave_matrices,
    wall_contact,
)
from sysid.teleoperation.scenarios import (
    DEFAULT_CONTACT,
    ContactScenario,
    TrackingScenario,
)
from sysid.testbed import Testbed
from sysid.trace import TRACE_SIGNALS, Trace

__all__ = ["simulate"]

Scenario = ContactScenario | TrackingScenario

PROGRESS_TICKS = 500  # how often the progress callback hears of the ticks done


def simulate(
    testbed: Testbed,
    *,
    lam,
    compensation: Compensation | Sequence[Compensation] = STANDARD,
    mu: float = 1.0,
    scenario: Scenario | Sequence[Scenario] = DEFAULT_CONTACT,
    rng: np.random.Generator | None = None,
    names: Sequence[str] | None = None,
    record: Sequence[str] = TRACE_SIGNALS,
    substeps: int = 8,
    fault_at_tick: int | None = None,
    bilateral: bool = False,
    progress: Callable[[int], object] | None = None,
) -> Trace:
    """Run a batch of closed loops on the testbed; see the module docstring.

    Parameters
    ----------
    testbed : Testbed
        Plant, sensors, slave servo gains, loop rate and delay.
    lam : float or array (batch,)
        Force-feedback gains.
    compensation : Compensation or sequence (batch,)
        Compensator of each run (:func:`sysid.teleoperation.compensators.compensation_for`).
    mu : float
        Position scale.
    scenario : ContactScenario or TrackingScenario, or a sequence of them (batch,)
        The hand's intended path; a sequence gives each run its own (all of the same duration),
        e.g. the tracking and the contact runs of :func:`sysid.teleoperation.gain_sweep.transparency`
        in one batch.
    rng : numpy Generator
        Source of sensor and actuator noise (required when the testbed has noise). Every run of a
        batch sees the same noise sequences (common random numbers), so a run's result does not
        depend on which other runs share its batch.
    names : sequence of str, optional
        A name per run, kept in the trace.
    record : sequence of signal names
        Which of :data:`sysid.trace.TRACE_SIGNALS` to keep (a sweep keeps only what the criterion
        needs).
    substeps : int
        Sub-steps of a period in which the contact mode switches.
    fault_at_tick : int, optional
        Inject a NaN into the force sensor reading at this tick (to exercise the safe state).
    bilateral : bool
        A wall that pulls as well as pushes (always in contact): the linear plant of
        :mod:`sysid.teleoperation.internal_loop`, for checking the simulation against the linear
        analysis.
    progress : callable, optional
        Called with the number of ticks done since its last call, every few hundred ticks.

    Returns
    -------
    Trace
        Per run and recorded signal, the samples at kT, k = 0 ... duration_s fs - 1.

    Notes
    -----
    Per tick k: sensors at kT, the controller's step (Eq. 1-5, :mod:`sysid.teleoperation.controller`),
    the commands through the delay line and the DAC, then the plant over [kT, (k+1)T):
    x[k+1] = Ad x[k] + Bd [Ff_applied[k], xu(kT + T/2), vu(kT + T/2)] for the master with the hand
    (through the drive chain when the testbed has one), and the slave's exact step in its contact
    mode (module docstring).

    Examples
    --------
    Two gains of the standard controller on the noise-free testbed, 1.2 s each:

    >>> import numpy as np
    >>> from sysid.teleoperation.scenarios import ContactScenario
    >>> from sysid.teleoperation.simulate import simulate
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> trace = simulate(DEFAULT_TESTBED.ideal(), lam=np.array([2.0, 4.0]),
    ...                  scenario=ContactScenario(duration_s=1.2), record=("contact_force_n",))
    >>> trace["contact_force_n"].shape  # (runs, ticks at 5 kHz)
    (2, 6000)
    >>> bool(trace["contact_force_n"][0, -1] > 0)  # pressing on the wall at the end
    True
    """
    plan = _plan(testbed, lam=lam, compensation=compensation, mu=mu, scenario=scenario, rng=rng, names=names,
                 record=record, substeps=substeps, fault_at_tick=fault_at_tick, bilateral=bilateral)
    run = _single_run(plan, progress) if plan.n_runs == 1 else _batch_run(plan, progress)
    return _trace(plan, run)


@dataclass(frozen=True)
class _Plant:
    """The plant over one period T of the testbed's loop (read-only arrays)."""

    Ad: np.ndarray  # (4, 4) master with the hand, state [xm, vm, xh, vh]
    Bd: np.ndarray  # (4, 3) its inputs [Ff, xu, vu]
    slave: tuple[np.ndarray, np.ndarray]  # [[Phi | Gamma]] (2, 3), free and in contact, over T
    slave_sub: tuple[np.ndarray, np.ndarray]  # the same over T / substeps
    chain: DriveChain | None  # the master behind the testbed's latency and drive pole (None: neither)


@dataclass(frozen=True)
class _Path:
    """The hand's anchor over a run, in master coordinates (the slave's path / mu), read-only."""

    xu: np.ndarray  # (n,) at kT
    vu_mid: np.ndarray  # (n,) velocity at kT + T/2
    drive: np.ndarray  # (4, n) the anchor's part of x[k+1]: Bd[:, 1] xu(kT + T/2) + Bd[:, 2] vu(kT + T/2)


@dataclass(frozen=True)
class _Plan:
    """Everything the runs of one :func:`simulate` call need, checked and computed before the first tick.

    Arrays with a ``runs`` axis have one column per run, or a single column shared by every run.
    """

    n_runs: int
    n_ticks: int
    rate_hz: float
    time_s: np.ndarray  # (n,) kT
    names: tuple[str, ...]  # one per run
    controllers: tuple[ControllerParams, ...]  # one per run
    plant: _Plant
    xu: np.ndarray  # (n,) or (n, runs): the anchor at kT, master coordinates
    vu_mid: np.ndarray  # (n,) or (n, runs)
    drive: np.ndarray  # (n, 4, runs or 1); (n, 5, ...) with the drive chain (its state is not driven)
    xw: float  # the wall's surface [m]
    ke: float  # the wall's stiffness [N/m] and damping [N s/m]
    be: float
    ku: float  # the hand's stiffness [N/m] and damping [N s/m] (for the felt force)
    bu: float
    mu: float
    encoder_m: float  # master encoder step [m] (0: not quantised)
    encoder_s: float  # slave encoder step [m]
    dac_n: float  # DAC step [N]
    force_limit_n: float  # the command's saturation [N]: the motor's, or the drive's if smaller
    sensor_noise_n: np.ndarray | None  # (n,) force sensor noise, common to every run
    actuator_noise_n: np.ndarray | None  # (n,) master actuator noise, common to every run
    fault_at_tick: int | None
    bilateral: bool
    substeps: int
    record: tuple[str, ...]
    hold_start_s: float  # the latest of the contact scenarios' (0 for tracking only)


@dataclass(frozen=True)
class _Run:
    """What the tick loop returns: the recorded signals (runs, n) and the controllers' counters (runs,)."""

    signals: dict[str, np.ndarray]
    fault: np.ndarray
    fault_tick: np.ndarray
    saturated_ticks: np.ndarray


def _read_only(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.flags.writeable = False


@lru_cache(maxsize=4)
def _plant(testbed: Testbed, period_s: float, substeps: int) -> _Plant:
    """Exact ZOH matrices of the master with the hand (and its drive chain) and of both slave modes
    over T and T/substeps.

    Memoised (the testbed is a frozen dataclass): a sweep, the transparency runs and repeated single
    runs share one matrix exponential per mode.
    """
    A, B, _, _ = testbed.master_model().state_space()
    Ad, Bd = zoh_matrices(A, B, period_s)
    chain = None
    drive = testbed.drive_chain()
    if drive.delay_s > 0 or drive.drive_pole_hz is not None:
        chain = drive_chain(A, B, period_s, delay_s=drive.delay_s, pole_hz=drive.drive_pole_hz)
    ms, ke, be = testbed.slave.mass, testbed.environment.stiffness, testbed.environment.damping
    slave = slave_matrices(ms, ke, be, period_s)
    slave_sub = slave_matrices(ms, ke, be, period_s / substeps)
    _read_only(Ad, Bd, *slave, *slave_sub)
    return _Plant(Ad, Bd, slave, slave_sub, chain)


@lru_cache(maxsize=8)
def _path(testbed: Testbed, scenario: Scenario, n_ticks: int, period_s: float, substeps: int, mu: float) -> _Path:
    """The scenario's anchor at kT and at the middle of each period, and its drive of the master
    (:class:`_Path`), memoised like :func:`_plant` (whose Bd it uses)."""
    Bd = _plant(testbed, period_s, substeps).Bd
    t = np.arange(n_ticks) * period_s
    xw = testbed.environment.position
    xu, _ = scenario.path(t, xw)
    xu_mid, vu_mid = scenario.path(t + 0.5 * period_s, xw)
    xu, xu_mid, vu_mid = xu / mu, xu_mid / mu, vu_mid / mu
    drive = np.outer(Bd[:, 1], xu_mid) + np.outer(Bd[:, 2], vu_mid)
    _read_only(xu, vu_mid, drive)
    return _Path(xu, vu_mid, drive)


def _batch_of(lam, compensation) -> tuple[np.ndarray, list[Compensation]]:
    """(gains, compensations), one per run: a single value is shared by every run."""
    lam_arr = np.atleast_1d(np.asarray(lam, dtype=float))
    if lam_arr.ndim != 1:
        raise ParameterError(f"lam must be a number or a 1-D array (got shape {lam_arr.shape})")
    comps = [compensation] if isinstance(compensation, Compensation) else list(compensation)
    if not comps or not all(isinstance(c, Compensation) for c in comps):
        raise ParameterError("compensation must be a Compensation or a sequence of them")
    n = max(lam_arr.size, len(comps))
    if lam_arr.size not in (1, n) or len(comps) not in (1, n):
        raise ParameterError(f"lam ({lam_arr.size}) and compensation ({len(comps)}) sizes differ")
    return np.broadcast_to(lam_arr, (n,)).copy(), comps * n if len(comps) == 1 else comps


def _plan(testbed: Testbed, *, lam, compensation, mu: float, scenario, rng: np.random.Generator | None,
          names: Sequence[str] | None, record: Sequence[str], substeps: int, fault_at_tick: int | None,
          bilateral: bool) -> _Plan:
    """Check every argument of :func:`simulate` and compute what its runs need."""
    scenarios: list[Scenario] = list(scenario) if isinstance(scenario, (list, tuple)) else [scenario]
    for sc in scenarios:
        sc.check(for_criterion=False)
    if not (math.isfinite(mu) and mu > 0):
        raise ParameterError(f"{mu=} must be positive")
    if substeps < 1:
        raise ParameterError(f"{substeps=} must be at least 1")
    unknown = set(record) - set(TRACE_SIGNALS)
    if unknown:
        raise ParameterError(f"unknown trace signals {sorted(unknown)}; known: {', '.join(TRACE_SIGNALS)}")
    lams, comps = _batch_of(lam, compensation)
    n_runs = lams.size
    if len(scenarios) not in (1, n_runs):
        raise ParameterError(f"{len(scenarios)} scenarios for a batch of {n_runs} runs: give one, or one per run")
    names = ("",) * n_runs if names is None else tuple(names)
    if len(names) != n_runs:
        raise ParameterError(f"{len(names)} names for a batch of {n_runs} runs")
    master, slave, env = testbed.master, testbed.slave, testbed.environment
    if (master.actuator_noise > 0 or slave.force_sensor_noise > 0) and rng is None:
        raise ParameterError("simulate needs an rng for the testbed's sensor and actuator noise")
    fs = testbed.loop.rate_hz
    T = 1.0 / fs
    n = int(round(scenarios[0].duration_s * fs))
    if any(int(round(sc.duration_s * fs)) != n for sc in scenarios):
        raise ParameterError("the scenarios of one batch must have the same duration_s")
    controllers = tuple(ControllerParams.from_testbed(testbed, lam=float(g), mu=mu, compensation=c)
                        for g, c in zip(lams, comps, strict=True))

    plant = _plant(testbed, T, substeps)
    if len(set(scenarios)) > 1:
        paths = [_path(testbed, sc, n, T, substeps, mu) for sc in scenarios]
        xu = np.stack([q.xu for q in paths], axis=1)
        vu_mid = np.stack([q.vu_mid for q in paths], axis=1)
        drive = np.stack([q.drive.T for q in paths], axis=2)
    else:
        path = _path(testbed, scenarios[0], n, T, substeps, mu)
        xu, vu_mid, drive = path.xu, path.vu_mid, path.drive.T[:, :, None]
    if plant.chain is not None:  # the anchor does not drive the drive's force
        drive = np.concatenate([drive, np.zeros((n, 1, drive.shape[2]))], axis=1)

    # Common random numbers: one sequence for every run of the batch (see simulate's rng).
    sensor_noise = None
    if slave.force_sensor_noise > 0:
        assert rng is not None
        sensor_noise = slave.force_sensor_noise * rng.standard_normal(n)
    actuator_noise = None
    if master.actuator_noise > 0:
        assert rng is not None
        actuator_noise = master.actuator_noise * rng.standard_normal(n)

    return _Plan(
        n_runs=n_runs, n_ticks=n, rate_hz=fs, time_s=np.arange(n) * T, names=names, controllers=controllers,
        plant=plant,
        xu=xu, vu_mid=vu_mid, drive=drive, xw=env.position, ke=env.stiffness, be=env.damping,
        ku=testbed.user.stiffness, bu=testbed.user.damping, mu=float(mu),
        encoder_m=master.encoder_resolution, encoder_s=slave.encoder_resolution, dac_n=master.force_resolution,
        force_limit_n=testbed.command_limit()[0], sensor_noise_n=sensor_noise, actuator_noise_n=actuator_noise,
        fault_at_tick=fault_at_tick, bilateral=bilateral, substeps=substeps, record=tuple(record),
        hold_start_s=max(getattr(sc, "hold_start_s", 0.0) for sc in scenarios),
    )


def _batch_run(plan: _Plan, progress: Callable[[int], object] | None) -> _Run:
    """The tick loop on numpy arrays over the batch (module docstring)."""
    ctrl = BatchController(plan.controllers)
    n, runs, d = plan.n_ticks, plan.n_runs, plan.controllers[0].delay_samples
    chain = plan.plant.chain
    if chain is None:
        Ad, bF = plan.plant.Ad, plan.plant.Bd[:, 0:1]
        X = np.zeros((4, runs))
    else:
        Ad, b_early, b_late, b_noise = chain.Ad, chain.b_early[:, None], chain.b_late[:, None], chain.b_noise[:, None]
        X = np.zeros((5, runs))
        m = chain.delay_ticks + 1
        held = [np.zeros(runs) for _ in range(m)]  # the drive's delay line: slot k % m holds tick k - m
    mats, sub_mats = plan.plant.slave, plan.plant.slave_sub
    xu, vu_mid, drive = plan.xu, plan.vu_mid, plan.drive
    xw, ke, be, ku, bu, mu = plan.xw, plan.ke, plan.be, plan.ku, plan.bu, plan.mu
    enc_m, enc_s, dac, flim = plan.encoder_m, plan.encoder_s, plan.dac_n, plan.force_limit_n
    sensor_noise, act_noise, fault_at = plan.sensor_noise_n, plan.actuator_noise_n, plan.fault_at_tick
    contact_of = always_contact if plan.bilateral else wall_contact

    X[0] = X[2] = xu[0]
    p = np.broadcast_to(mu * xu[0] - xw, (runs,)).astype(float)  # the slave, relative to the wall
    v = np.zeros(runs)
    Z = np.empty((3, runs))
    in_contact = contact_of(p, v, ke, be)
    out = {name: np.empty((runs, n)) for name in plan.record}
    rec = out.get
    fifo_F = [np.zeros(runs) for _ in range(d)]
    fifo_u = [np.zeros(runs) for _ in range(d)]
    for k in range(n):
        xm_true = X[0]
        xs_true = p + xw
        Fc = np.where(in_contact, ke * p + be * v, 0.0)
        Fs = Fc + sensor_noise[k] if sensor_noise is not None else Fc
        if k == fault_at:
            Fs = np.full(runs, np.nan)
        cmd = ctrl.step((quantize(xm_true, enc_m), quantize(xs_true, enc_s), Fs))
        if d:
            F_app = fifo_F.pop(0)
            fifo_F.append(cmd.master_force_n)
            u_app = fifo_u.pop(0)
            fifo_u.append(cmd.slave_force_n)
        else:
            F_app, u_app = cmd.master_force_n, cmd.slave_force_n
        F_act = np.minimum(np.maximum(quantize(F_app, dac), -flim), flim)  # np.clip's values, faster
        if chain is not None:
            i = k % m
            early, held[i] = held[i], F_act
            late = held[(k + 1) % m]
        if act_noise is not None:
            F_act = F_act + act_noise[k]
        if out:
            if (s := rec("master_position_m")) is not None:
                s[:, k] = xm_true
            if (s := rec("handle_position_m")) is not None:
                s[:, k] = X[2]
            if (s := rec("slave_position_m")) is not None:
                s[:, k] = xs_true
            if (s := rec("slave_command_m")) is not None:
                s[:, k] = cmd.slave_command_m
            if (s := rec("sensed_force_n")) is not None:
                s[:, k] = Fs
            if (s := rec("feedback_force_n")) is not None:
                s[:, k] = F_act
            if (s := rec("contact_force_n")) is not None:
                s[:, k] = Fc
            if (s := rec("hand_force_n")) is not None:
                s[:, k] = ku * (X[2] - xu[k]) + bu * (X[3] - vu_mid[k])
            if (s := rec("cancel_estimate_m")) is not None:
                s[:, k] = cmd.cancel_estimate_m
            if (s := rec("intended_position_m")) is not None:
                s[:, k] = mu * xu[k]
        # The plant over [kT, (k+1)T).
        if chain is None:
            X = Ad @ X + bF * F_act + drive[k]
        else:
            X = Ad @ X + b_early * early + b_late * late + drive[k]
            if act_noise is not None:
                X = X + b_noise * act_noise[k]
        Z[0], Z[1], Z[2] = p, v, u_app
        p1, v1 = advance_slave(Z, in_contact, mats)
        next_contact = contact_of(p1, v1, ke, be)
        switched = next_contact != in_contact
        if switched.any():  # redo those periods in sub-steps
            idx = np.nonzero(switched)[0]
            Zs = Z[:, idx]
            for _ in range(plan.substeps):
                Zs[:2] = advance_slave(Zs, contact_of(Zs[0], Zs[1], ke, be), sub_mats)
            p1[idx], v1[idx] = Zs[0], Zs[1]
            next_contact[idx] = contact_of(Zs[0], Zs[1], ke, be)
        p, v, in_contact = p1, v1, next_contact  # the mode of the next period, from the same values
        if progress is not None and (k + 1) % PROGRESS_TICKS == 0:
            progress(PROGRESS_TICKS)
    if progress is not None and n % PROGRESS_TICKS:
        progress(n % PROGRESS_TICKS)
    st = ctrl.state
    return _Run(out, st.fault.copy(), st.fault_tick.copy(), st.saturated_ticks.copy())


def _single_run(plan: _Plan, progress: Callable[[int], object] | None) -> _Run:
    """The tick loop of one run on Python floats, with :meth:`Controller.step`'s arithmetic written out.

    Notes
    -----
    Every number is a local variable (no attribute lookups, no numpy scalars in the loop), which
    is what makes it about 20 times faster than the batch loop for one run.

    * The controller's part keeps ``Controller.step``'s operations and their order; where ``step``
      skips an identity filter (b = a = [1]: y = x exactly) or the cancellation, so does this loop.
    * The controller's delay line of applied forces is the hardware's: both hold the last d
      commands (after a fault the controller reads it no more).
    * The quantisers equal :func:`sysid.teleoperation.plant.quantize`: Python's ``round`` and
      numpy's both round half to even; a non-finite value passes unchanged (and latches the safe state).
    * A period whose contact mode switches is redone in sub-steps with numpy's matrix product on a
      (3, 1) array, as :func:`sysid.teleoperation.plant.advance_slave` does for a batch of one.

    The batch loop sums the master's matrix product in another order, so the two loops agree to
    rounding, not bit for bit.
    """
    c = plan.controllers[0]
    n, d = plan.n_ticks, c.delay_samples
    # The controller (ControllerParams; Controller.step's order of operations).
    nlam, mu, kp, kd_fs, damp_fs = -c.lam, c.mu, c.kp, c.kd_fs, c.damping_fs
    lim, slim = c.force_limit_n, c.slave_force_limit_n
    pr, fr = c.position_range_m, c.force_range_n
    force_f = None if c.force_filter.is_identity else c.force_filter
    command_f = None if c.command_filter.is_identity else c.command_filter
    cancel_f = c.cancel_filter
    force_z = [0.0] * c.force_filter.order
    command_z = [0.0] * c.command_filter.order
    cancel_z = [0.0] * (cancel_f.order if cancel_f is not None else 0)
    xm_prev: float | None = None
    e_prev: float | None = None
    fault, fault_tick, saturated = False, -1, 0
    # The plant (Python floats).
    (a00, a01, a02, a03), (a10, a11, a12, a13), (a20, a21, a22, a23), (a30, a31, a32, a33) = plan.plant.Ad.tolist()
    b0, b1, b2, b3 = plan.plant.Bd[:, 0].tolist()
    dr0, dr1, dr2, dr3 = (plan.drive[:, i, 0].tolist() for i in range(4))
    (f00, f01, f02), (f10, f11, f12) = plan.plant.slave[0].tolist()
    (c00, c01, c02), (c10, c11, c12) = plan.plant.slave[1].tolist()
    sub_free, sub_contact = plan.plant.slave_sub
    xw, ke, be, bilateral, substeps = plan.xw, plan.ke, plan.be, plan.bilateral, plan.substeps
    enc_m, enc_s, dac, flim = plan.encoder_m, plan.encoder_s, plan.dac_n, plan.force_limit_n
    sn = plan.sensor_noise_n.tolist() if plan.sensor_noise_n is not None else None
    an = plan.actuator_noise_n.tolist() if plan.actuator_noise_n is not None else None
    fault_at = -1 if plan.fault_at_tick is None else plan.fault_at_tick
    ring_F, ring_u = [0.0] * d, [0.0] * d  # the hardware's delay lines: slot k % d holds tick k - d
    chain = plan.plant.chain
    if chained := chain is not None:  # the master behind the drive: state [xm, vm, xh, vh, fd]
        ((g00, g01, g02, g03, g04), (g10, g11, g12, g13, g14), (g20, g21, g22, g23, g24),
         (g30, g31, g32, g33, g34), (g40, g41, g42, g43, g44)) = chain.Ad.tolist()
        e0, e1, e2, e3, e4 = chain.b_early.tolist()
        l0, l1, l2, l3, l4 = chain.b_late.tolist()
        n0, n1, n2, n3, n4 = chain.b_noise.tolist()
        m = chain.delay_ticks + 1
        held = [0.0] * m  # the drive's delay line: slot k % m holds tick k - m
    r_xm, r_xh, r_vh, r_xs, r_xc, r_fs, r_ff, r_fc, r_hat = ([0.0] * n for _ in range(9))

    x0 = x2 = float(plan.xu[0])
    x1 = x3 = x4 = 0.0
    p, v = plan.mu * float(plan.xu[0]) - xw, 0.0
    inc = bilateral or (p > 0 and ke * p + be * v > 0)
    inf = math.inf
    for k in range(n):
        # Sensors at kT.
        Fc = ke * p + be * v if inc else 0.0
        Fs = Fc + sn[k] if sn is not None else Fc
        if k == fault_at:
            Fs = math.nan
        xs_true = p + xw
        xm = enc_m * round(x0 / enc_m) if enc_m > 0 and abs(x0) < inf else x0
        xs = enc_s * round(xs_true / enc_s) if enc_s > 0 and abs(xs_true) < inf else xs_true
        # The controller: Controller.step.
        if fault or not (abs(xm) <= pr and abs(xs) <= pr and abs(Fs) <= fr):
            if not fault:
                fault, fault_tick = True, k
            F = u = xc = xhat = 0.0
        else:
            if xm_prev is None:
                xm_prev = xm
            y = Fs if force_f is None else tdf2_step(force_f.b, force_f.a, force_z, Fs)
            F = nlam * y - damp_fs * (xm - xm_prev)
            if F > lim or F < -lim:
                F = lim if F > 0 else -lim
                saturated += 1
            applied = ring_F[k % d] if d else F
            xhat = 0.0 if cancel_f is None else tdf2_step(cancel_f.b, cancel_f.a, cancel_z, applied)
            xc = mu * (xm - xhat)
            if command_f is not None:
                xc = tdf2_step(command_f.b, command_f.a, command_z, xc)
            e = xc - xs
            if e_prev is None:
                e_prev = e
            u = kp * e + kd_fs * (e - e_prev)
            if u > slim or u < -slim:
                u = slim if u > 0 else -slim
            xm_prev, e_prev = xm, e
        # The hardware: the delay line, the DAC, the actuator noise.
        if d:
            i = k % d
            F_app, ring_F[i] = ring_F[i], F
            u_app, ring_u[i] = ring_u[i], u
        else:
            F_app, u_app = F, u
        Fa = dac * round(F_app / dac) if dac > 0 and abs(F_app) < inf else F_app
        Fa = flim if Fa > flim else (-flim if Fa < -flim else Fa)
        F_cmd = Fa  # what the drive chain receives; the actuator noise acts after it
        if an is not None:
            Fa += an[k]
        r_xm[k], r_xh[k], r_vh[k], r_xs[k], r_xc[k] = x0, x2, x3, xs_true, xc
        r_fs[k], r_ff[k], r_fc[k], r_hat[k] = Fs, Fa, Fc, xhat
        # The plant over [kT, (k+1)T): the master with the hand (exact ZOH), then the slave.
        if chained:
            i = k % m
            early, held[i] = held[i], F_cmd
            late = held[(k + 1) % m]
            na = an[k] if an is not None else 0.0
            x0, x1, x2, x3, x4 = (
                g00 * x0 + g01 * x1 + g02 * x2 + g03 * x3 + g04 * x4 + e0 * early + l0 * late + n0 * na + dr0[k],
                g10 * x0 + g11 * x1 + g12 * x2 + g13 * x3 + g14 * x4 + e1 * early + l1 * late + n1 * na + dr1[k],
                g20 * x0 + g21 * x1 + g22 * x2 + g23 * x3 + g24 * x4 + e2 * early + l2 * late + n2 * na + dr2[k],
                g30 * x0 + g31 * x1 + g32 * x2 + g33 * x3 + g34 * x4 + e3 * early + l3 * late + n3 * na + dr3[k],
                g40 * x0 + g41 * x1 + g42 * x2 + g43 * x3 + g44 * x4 + e4 * early + l4 * late + n4 * na,
            )
        else:
            x0, x1, x2, x3 = (
                a00 * x0 + a01 * x1 + a02 * x2 + a03 * x3 + b0 * Fa + dr0[k],
                a10 * x0 + a11 * x1 + a12 * x2 + a13 * x3 + b1 * Fa + dr1[k],
                a20 * x0 + a21 * x1 + a22 * x2 + a23 * x3 + b2 * Fa + dr2[k],
                a30 * x0 + a31 * x1 + a32 * x2 + a33 * x3 + b3 * Fa + dr3[k],
            )
        if inc:
            p1, v1 = c00 * p + c01 * v + c02 * u_app, c10 * p + c11 * v + c12 * u_app
        else:
            p1, v1 = f00 * p + f01 * v + f02 * u_app, f10 * p + f11 * v + f12 * u_app
        if not bilateral:
            inc1 = p1 > 0 and ke * p1 + be * v1 > 0
            if inc1 != inc:  # the mode switched within the period: redo it in sub-steps
                Z = np.array([[p], [v], [u_app]])
                for _ in range(substeps):
                    zp, zv = float(Z[0, 0]), float(Z[1, 0])
                    Z[:2] = (sub_contact if zp > 0 and ke * zp + be * zv > 0 else sub_free) @ Z
                p1, v1 = float(Z[0, 0]), float(Z[1, 0])
                inc1 = p1 > 0 and ke * p1 + be * v1 > 0
            inc = inc1
        p, v = p1, v1
        if progress is not None and (k + 1) % PROGRESS_TICKS == 0:
            progress(PROGRESS_TICKS)
    if progress is not None and n % PROGRESS_TICKS:
        progress(n % PROGRESS_TICKS)

    kept = {"master_position_m": r_xm, "handle_position_m": r_xh, "slave_position_m": r_xs,
            "slave_command_m": r_xc, "sensed_force_n": r_fs, "feedback_force_n": r_ff,
            "contact_force_n": r_fc, "cancel_estimate_m": r_hat}
    signals = {}
    for name in plan.record:
        if name == "hand_force_n":  # the batch loop's ku (xh - xu[k]) + bu (vh - vu[k]), elementwise
            x = plan.ku * (np.array(r_xh) - plan.xu) + plan.bu * (np.array(r_vh) - plan.vu_mid)
        elif name == "intended_position_m":
            x = plan.mu * plan.xu
        else:
            x = np.array(kept[name], dtype=float)
        signals[name] = x[None, :]
    return _Run(signals, np.array([fault]), np.array([fault_tick]), np.array([saturated]))


def _trace(plan: _Plan, run: _Run) -> Trace:
    return Trace(
        time_s=plan.time_s.copy(),
        signals=run.signals,
        lam=np.array([c.lam for c in plan.controllers]),
        names=plan.names,
        fault=run.fault,
        fault_tick=run.fault_tick,
        saturated_ticks=run.saturated_ticks,
        wall_m=plan.xw,
        hold_start_s=plan.hold_start_s,
        rate_hz=plan.rate_hz,
        force_limit_n=float(plan.force_limit_n),
    )
