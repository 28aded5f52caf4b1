"""The teleoperator in closed loop: master with the hand, PD-servoed slave, unilateral wall, controller.

Plant (integrated exactly between servo ticks, :mod:`sysid.teleoperation.plant`)
--------------------------------------------------------------------------------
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
  pulls). Each contact mode (free, in contact) is linear and advanced with its own exact ZOH matrices.
  The mode is chosen at the start of the period; if the state at the end of the period disagrees
  with that mode (contact made or lost within the period), that period is redone with ``substeps``
  (default 8) exact sub-steps, choosing the mode at the start of each (the switching instant is then
  resolved to T/8 = 25 us: at a 30 mm/s strike, under 1 um of penetration).
* Sensors at each tick k (sampled at kT): the encoders are quantised to their resolution, the force
  sensor reads Fc(kT) plus white noise. Actuators: the master command passes the DAC (quantised to
  ``force_resolution``, clipped at ``force_limit``) and gains white actuator noise. Both commands act
  ``loop.delay_samples`` ticks after the measurements they were computed from
  (:mod:`sysid.teleoperation.internal_loop`); the controller holds the communication delay
  ``loop.comm_delay_samples`` between its master's and its slave's side
  (:mod:`sysid.teleoperation.controller`).

How a run is computed
---------------------
:func:`simulate` checks its arguments and gathers everything the runs need into one frozen plan
(:class:`_Plan`: the discretised plant, the path, the noise sequences, each run's
:class:`~sysid.teleoperation.controller.ControllerParams`, what to record), runs the tick loop, and
packs the recorded signals into a :class:`~sysid.trace.Trace`. There is one tick loop, and a single
run is a batch of one: the loop's lines mean the same on Python floats and on numpy arrays
(:mod:`sysid.teleoperation.elementwise`). One run ticks a
:class:`~sysid.teleoperation.controller.Controller` on floats (a few microseconds per tick); a batch
(e.g. every gain and compensator of a sweep) ticks a
:class:`~sysid.teleoperation.controller.BatchController` on arrays, one element per run (the Python
loop runs over ticks only: tens of microseconds per tick, nearly whatever the batch's size). The
controller is the one a real loop runs, so every command of the trace is what ``Controller.step``
returns for that run's sensor readings, bit for bit. The plant's steppers multiply the same
matrices out term by term (floats) or with BLAS (arrays), so a run alone and the same run in a batch
agree to rounding.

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
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sysid.errors import ParameterError
from sysid.teleoperation.compensators import STANDARD, Compensation
from sysid.teleoperation.controller import BatchController, Controller, ControllerParams
from sysid.teleoperation.elementwise import ARRAYS, FLOATS
from sysid.teleoperation.plant import PlantMatrices, Stepper, array_stepper, float_stepper, plant_matrices
from sysid.teleoperation.scenarios import (
    DEFAULT_CONTACT,
    ContactScenario,
    TrackingScenario,
)
from sysid.testbed import Testbed
from sysid.trace import TRACE_SIGNALS, Trace

__all__ = ["DEFAULT_OPTIONS", "SimulationOptions", "simulate"]

Scenario = ContactScenario | TrackingScenario

PROGRESS_TICKS = 500  # how often the progress callback hears of the ticks done


@dataclass(frozen=True)
class SimulationOptions:
    """How :func:`simulate` runs its batch, beyond the gains, compensators and scenarios.

    Attributes
    ----------
    mu : float
        Position scale.
    bilateral : bool
        A wall that pulls as well as pushes (always in contact): the linear plant of
        :mod:`sysid.teleoperation.internal_loop`, for checking the simulation against the linear
        analysis.
    names : sequence of str, optional
        A name per run, kept in the trace.
    substeps : int
        Sub-steps of a period in which the contact mode switches.
    fault_at_tick : int, optional
        Inject a NaN into the force sensor reading at this tick (to exercise the safe state).
    """

    mu: float = 1.0
    bilateral: bool = False
    names: tuple[str, ...] | None = None
    substeps: int = 8
    fault_at_tick: int | None = None


DEFAULT_OPTIONS = SimulationOptions()


def simulate(
    testbed: Testbed,
    *,
    lam,
    compensation: Compensation | Sequence[Compensation] = STANDARD,
    scenario: Scenario | Sequence[Scenario] = DEFAULT_CONTACT,
    rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
    record: Sequence[str] = TRACE_SIGNALS,
    options: SimulationOptions = DEFAULT_OPTIONS,
    progress: Callable[[int], object] | None = None,
) -> Trace:
    """Run a batch of closed loops on the testbed; see the module docstring.

    Parameters
    ----------
    testbed : Testbed
        Plant, sensors, slave servo gains, loop rate and delays.
    lam : float or array (batch,)
        Force-feedback gains.
    compensation : Compensation or sequence (batch,)
        Compensator of each run (:func:`sysid.teleoperation.compensators.compensation_for`).
    scenario : ContactScenario or TrackingScenario, or a sequence of them (batch,)
        The hand's intended path; a sequence gives each run its own (all of the same duration),
        e.g. the tracking and the contact runs of :func:`sysid.teleoperation.transparency.transparency`
        in one batch.
    rng : numpy Generator, or a sequence of them (batch,)
        Source of sensor and actuator noise (required when the testbed has noise). With one
        generator every run of a batch sees the same noise sequences (common random numbers), so a
        run's result does not depend on which other runs share its batch; a sequence gives each run
        its own (a run with generator g is the run alone with g; runs given the same generator
        object share its noise), e.g. several strikes with independent noise at one gain.
    record : sequence of signal names
        Which of :data:`sysid.trace.TRACE_SIGNALS` to keep (a sweep keeps only what the criterion
        needs).
    options : SimulationOptions
        Position scale, the wall's kind, the runs' names, sub-steps, an injected fault.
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
    plan = _plan(testbed, lam, compensation, scenario, rng, record, options)
    return _trace(plan, _tick_loop(plan, progress))


@dataclass(frozen=True)
class _Path:
    """The hand's anchor over a run, in master coordinates (the slave's path / mu), read-only."""

    xu: np.ndarray  # (n,) at kT
    vu_mid: np.ndarray  # (n,) velocity at kT + T/2
    anchor: np.ndarray  # (n, n_states): Bd[:, 1] xu(kT + T/2) + Bd[:, 2] vu(kT + T/2), 0 in the drive's row


@dataclass(frozen=True)
class _Plan:
    """Everything the runs of one :func:`simulate` call need, checked and computed before the first tick.

    Arrays with a ``runs`` axis have one column per run, or a single column shared by every run.
    """

    n_runs: int
    n_ticks: int
    rate_hz: float
    names: tuple[str, ...]  # one per run
    controllers: tuple[ControllerParams, ...]  # one per run
    plant: PlantMatrices
    xu: np.ndarray  # (n,) or (n, runs): the anchor at kT, master coordinates
    vu_mid: np.ndarray  # (n,) or (n, runs)
    anchor: np.ndarray  # (n, n_states, runs or 1)
    xw: float  # the wall's surface [m]
    ku: float  # the hand's stiffness [N/m] and damping [N s/m] (for the felt force)
    bu: float
    mu: float
    encoder_m: float  # master encoder step [m] (0: not quantised)
    encoder_s: float  # slave encoder step [m]
    dac_n: float  # DAC step [N]
    force_limit_n: float  # the command's saturation [N]: the motor's, or the drive's if smaller
    sensor_noise_n: np.ndarray | None  # (n,) force sensor noise common to every run, or (n, generators)
    actuator_noise_n: np.ndarray  # (n,) or (n, generators) master actuator noise (zeros: none)
    noise_of_run: np.ndarray | None  # (runs,): each run's column of the noises (None: one column for all)
    fault_at_tick: int | None
    bilateral: bool
    record: tuple[str, ...]
    hold_start_s: float  # the latest of the contact scenarios' (0 for tracking only)


@dataclass(frozen=True)
class _Run:
    """What the tick loop returns: the recorded signals (runs, n) and the controllers' counters (runs,)."""

    signals: dict[str, np.ndarray]
    fault: np.ndarray
    fault_tick: np.ndarray
    saturated_ticks: np.ndarray
    dissipated_j: np.ndarray


@lru_cache(maxsize=4)
def _plant(testbed: Testbed, period_s: float, substeps: int) -> PlantMatrices:
    """:func:`sysid.teleoperation.plant.plant_matrices`, memoised (the testbed is a frozen dataclass):
    a sweep, the transparency runs and repeated single runs share one matrix exponential per mode."""
    return plant_matrices(testbed, period_s, substeps)


@lru_cache(maxsize=8)
def _path(testbed: Testbed, scenario: Scenario, n_ticks: int, period_s: float, substeps: int, mu: float) -> _Path:
    """The scenario's anchor at kT and at the middle of each period, and its drive of the master
    (:class:`_Path`), memoised like :func:`_plant` (whose Bd it uses)."""
    plant = _plant(testbed, period_s, substeps)
    t = np.arange(n_ticks) * period_s
    xw = testbed.environment.position
    xu, _ = scenario.path(t, xw)
    xu_mid, vu_mid = scenario.path(t + 0.5 * period_s, xw)
    xu, xu_mid, vu_mid = xu / mu, xu_mid / mu, vu_mid / mu
    Bd = plant.Bd
    anchor = np.zeros((n_ticks, plant.n_states))  # the anchor does not drive the drive's force
    anchor[:, :4] = np.outer(xu_mid, Bd[:, 1]) + np.outer(vu_mid, Bd[:, 2])
    for a in (xu, vu_mid, anchor):
        a.flags.writeable = False
    return _Path(xu, vu_mid, anchor)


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


def _check(scenarios: list[Scenario], record: Sequence[str], options: SimulationOptions, n_runs: int) -> tuple:
    """Refuse what :func:`simulate` cannot run; return the runs' names."""
    for sc in scenarios:
        sc.check(for_criterion=False)
    if not (math.isfinite(options.mu) and options.mu > 0):
        raise ParameterError(f"mu={options.mu} must be positive")
    if options.substeps < 1:
        raise ParameterError(f"substeps={options.substeps} must be at least 1")
    unknown = set(record) - set(TRACE_SIGNALS)
    if unknown:
        raise ParameterError(f"unknown trace signals {sorted(unknown)}; known: {', '.join(TRACE_SIGNALS)}")
    if len(scenarios) not in (1, n_runs):
        raise ParameterError(f"{len(scenarios)} scenarios for a batch of {n_runs} runs: give one, or one per run")
    names = ("",) * n_runs if options.names is None else tuple(options.names)
    if len(names) != n_runs:
        raise ParameterError(f"{len(names)} names for a batch of {n_runs} runs")
    return names


def _anchor(testbed: Testbed, scenarios: list[Scenario], n: int, T: float, options: SimulationOptions):
    """(xu, vu_mid, anchor) of the batch: one column shared by every run, or one per run."""
    if len(set(scenarios)) > 1:
        paths = [_path(testbed, sc, n, T, options.substeps, options.mu) for sc in scenarios]
        return (np.stack([q.xu for q in paths], axis=1), np.stack([q.vu_mid for q in paths], axis=1),
                np.stack([q.anchor for q in paths], axis=2))
    path = _path(testbed, scenarios[0], n, T, options.substeps, options.mu)
    return path.xu, path.vu_mid, path.anchor[:, :, None]


def _plan(testbed: Testbed, lam, compensation, scenario, rng, record: Sequence[str],
          options: SimulationOptions) -> _Plan:
    """Check every argument of :func:`simulate` and compute what its runs need."""
    scenarios: list[Scenario] = list(scenario) if isinstance(scenario, (list, tuple)) else [scenario]
    lams, comps = _batch_of(lam, compensation)
    names = _check(scenarios, record, options, lams.size)
    master, slave, env = testbed.master, testbed.slave, testbed.environment
    rngs = _generators(rng, lams.size)
    if (master.actuator_noise > 0 or slave.force_sensor_noise > 0) and rngs is None:
        raise ParameterError("simulate needs an rng for the testbed's sensor and actuator noise")
    fs = testbed.loop.rate_hz
    T = 1.0 / fs
    n = int(round(scenarios[0].duration_s * fs))
    if any(int(round(sc.duration_s * fs)) != n for sc in scenarios):
        raise ParameterError("the scenarios of one batch must have the same duration_s")
    controllers = tuple(ControllerParams.from_testbed(testbed, lam=float(g), mu=options.mu, compensation=c)
                        for g, c in zip(lams, comps, strict=True))
    xu, vu_mid, anchor = _anchor(testbed, scenarios, n, T, options)
    # Common random numbers with one generator (see simulate's rng); each distinct generator draws
    # the sensor's sequence, then the actuator's, once.
    distinct = [] if rngs is None else list({id(g): g for g in rngs}.values())
    draws = [(_noise(slave.force_sensor_noise, g, n), _noise(master.actuator_noise, g, n)) for g in distinct]
    sensor_noise, actuator_noise = _columns(draws) if draws else (None, None)
    column = {id(g): i for i, g in enumerate(distinct)}
    noise_of_run = None if rngs is None or len(distinct) < 2 else np.array([column[id(g)] for g in rngs])
    return _Plan(
        n_runs=lams.size, n_ticks=n, rate_hz=fs, names=names, controllers=controllers,
        plant=_plant(testbed, T, options.substeps), xu=xu, vu_mid=vu_mid, anchor=anchor, xw=env.position,
        ku=testbed.user.stiffness, bu=testbed.user.damping, mu=float(options.mu),
        encoder_m=master.encoder_resolution, encoder_s=slave.encoder_resolution, dac_n=master.force_resolution,
        force_limit_n=testbed.command_limit()[0], sensor_noise_n=sensor_noise,
        actuator_noise_n=np.zeros(n) if actuator_noise is None else actuator_noise, noise_of_run=noise_of_run,
        fault_at_tick=options.fault_at_tick, bilateral=options.bilateral, record=tuple(record),
        hold_start_s=max(getattr(sc, "hold_start_s", 0.0) for sc in scenarios),
    )


def _generators(rng, n_runs: int) -> list[np.random.Generator] | None:
    """simulate's ``rng`` as a list of one generator (shared by every run) or one per run; None: none."""
    if rng is None:
        return None
    rngs = [rng] if isinstance(rng, np.random.Generator) else list(rng)
    if len(rngs) not in (1, n_runs) or not all(isinstance(g, np.random.Generator) for g in rngs):
        raise ParameterError(f"rng must be a numpy Generator or a sequence of one per run ({n_runs}); "
                             f"got {len(rngs)} item(s)")
    return rngs


def _noise(rms: float, rng: np.random.Generator, n: int) -> np.ndarray | None:
    """White noise of ``rms`` over n ticks, or None without noise."""
    if rms == 0:
        return None
    return rms * rng.standard_normal(n)


def _columns(draws: list) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(sensor, actuator) noise: a generator's (n,) sequences, or (n, generators) with several."""
    if len(draws) == 1:
        return draws[0]

    def stacked(i: int) -> np.ndarray | None:
        return None if draws[0][i] is None else np.stack([d[i] for d in draws], axis=1)

    return stacked(0), stacked(1)


class _PerRun:
    """A tick's noise for each run of a batch: the row of the generators' noises, taken at each
    run's column (``noise[k]`` as for a shared (n,) sequence or an (n, runs) array)."""

    def __init__(self, noise: np.ndarray, column_of_run: np.ndarray):
        self.noise, self.column_of_run = noise, column_of_run

    def __getitem__(self, k: int) -> np.ndarray:
        return self.noise[k, self.column_of_run]


def _per_run(noise: np.ndarray | None, plan: _Plan):
    """The noise as the tick loop and the plant index it: per run when the runs have several."""
    return noise if noise is None or plan.noise_of_run is None else _PerRun(noise, plan.noise_of_run)


class _Discard:
    """A batch's recording buffer for a signal that is not kept: writes vanish."""

    def __setitem__(self, key, value) -> None:
        pass


# The per-tick values the loop writes, in its order; hand_force_n and intended_position_m are computed
# from them (and the path) after the loop.
_WRITTEN = ("master_position_m", "handle_position_m", "handle_velocity", "slave_position_m", "slave_command_m",
            "sensed_force_n", "feedback_force_n", "contact_force_n", "cancel_estimate_m", "master_command_n",
            "passivity_energy_j", "passivity_damping_ns_per_m")


def _buffers(plan: _Plan, single: bool) -> dict:
    """One buffer per written value: for one run an ``array.array`` of doubles (every value is kept:
    a store costs less than a choice, and numpy reads the buffer without a copy), for a batch an
    array (n, runs) where the value is recorded, else one that discards."""
    n = plan.n_ticks
    if single:
        return {name: array("d", bytes(8 * n)) for name in _WRITTEN}
    wanted = set(plan.record)
    if "hand_force_n" in wanted:
        wanted |= {"handle_position_m", "handle_velocity"}
    return {name: np.empty((n, plan.n_runs)) if name in wanted else _Discard() for name in _WRITTEN}


def _stepper(plan: _Plan, single: bool) -> Stepper:
    """The plant of the runs, starting at rest on the path (the slave relative to the wall)."""
    if single:
        xu0 = float(plan.xu[0])
        return float_stepper(plan.plant, plan.anchor[:, :, 0], plan.actuator_noise_n, xu0=xu0,
                             p0=plan.mu * xu0 - plan.xw, bilateral=plan.bilateral)
    p0 = np.broadcast_to(plan.mu * plan.xu[0] - plan.xw, (plan.n_runs,)).astype(float)
    return array_stepper(plan.plant, plan.anchor, _per_run(plan.actuator_noise_n, plan), xu0=plan.xu[0], p0=p0,
                         bilateral=plan.bilateral)


def _tick_loop(plan: _Plan, progress: Callable[[int], object] | None) -> _Run:
    """The one tick loop, on floats for one run and on arrays for a batch (module docstring)."""
    single = plan.n_runs == 1
    ops = FLOATS if single else ARRAYS
    ctrl = Controller(plan.controllers[0]) if single else BatchController(plan.controllers)
    stepper = _stepper(plan, single)
    buffers = _buffers(plan, single)
    b_xm, b_xh, b_vh, b_xs, b_xc, b_fs, b_ff, b_fc, b_hat, b_cmd, b_e, b_alpha = (buffers[nm] for nm in _WRITTEN)
    n, d = plan.n_ticks, plan.controllers[0].delay_samples
    xw, hand = plan.xw, 2
    enc_m, enc_s, dac, flim = plan.encoder_m, plan.encoder_s, plan.dac_n, plan.force_limit_n
    sn = None if plan.sensor_noise_n is None else (plan.sensor_noise_n.tolist() if single
                                                   else _per_run(plan.sensor_noise_n, plan))
    an = plan.actuator_noise_n.tolist() if single else _per_run(plan.actuator_noise_n, plan)
    fault_at = -1 if plan.fault_at_tick is None else plan.fault_at_tick
    quantize, clip, step, master, slave = ops.quantize, ops.clip, ctrl.step, stepper.master, stepper.slave
    zero = 0.0 if single else np.zeros(plan.n_runs)
    x, inc, p, v, Fc = stepper.x0, stepper.contact0, stepper.p0, zero, stepper.Fc0
    ring_F, ring_u = [zero] * d, [zero] * d  # the hardware's delay lines: slot k % d holds tick k - d
    for k in range(n):
        Fs = Fc + sn[k] if sn is not None else Fc  # the sensors at kT
        if k == fault_at:
            Fs = Fs + math.nan
        xm_true, xs_true = x[0], p + xw
        cmd = step((quantize(xm_true, enc_m), quantize(xs_true, enc_s), Fs))
        if d:  # the hardware: the delay line, the DAC, the actuator noise
            i = k % d
            F_app, ring_F[i] = ring_F[i], cmd.master_force_n
            u_app, ring_u[i] = ring_u[i], cmd.slave_force_n
        else:
            F_app, u_app = cmd.master_force_n, cmd.slave_force_n
        F_act = clip(quantize(F_app, dac), flim)
        F_cmd, _, b_xc[k], b_hat[k], _, b_e[k], b_alpha[k] = cmd
        b_xm[k], b_xh[k], b_vh[k], b_xs[k], b_cmd[k] = xm_true, x[hand], x[hand + 1], xs_true, F_cmd
        b_fs[k], b_ff[k], b_fc[k] = Fs, F_act + an[k], Fc
        x = master(x, F_act, k)  # the plant over [kT, (k+1)T)
        p, v, inc, Fc = slave(p, v, u_app, inc)
        if progress is not None and (k + 1) % PROGRESS_TICKS == 0:
            progress(PROGRESS_TICKS)
    if progress is not None and n % PROGRESS_TICKS:
        progress(n % PROGRESS_TICKS)
    st = ctrl.state
    counters = (np.atleast_1d(np.asarray(c)).copy() for c in (st.fault, st.fault_tick, st.saturated_ticks,
                                                             st.dissipated_j))
    return _Run(_signals(plan, buffers), *counters)


def _signals(plan: _Plan, buffers: dict) -> dict[str, np.ndarray]:
    """The recorded signals (runs, n), from the loop's buffers (n values, or (n, runs))."""

    def kept(name):
        b = buffers[name]
        return np.frombuffer(b, dtype=float)[None, :].copy() if isinstance(b, array) else np.ascontiguousarray(b.T)

    xu = plan.xu if plan.xu.ndim == 1 else plan.xu.T  # broadcasts against (runs, n)
    vu = plan.vu_mid if plan.vu_mid.ndim == 1 else plan.vu_mid.T
    out = {}
    for name in plan.record:
        if name == "hand_force_n":  # ku (xh - xu[k]) + bu (vh - vu[k]), elementwise
            out[name] = plan.ku * (kept("handle_position_m") - xu) + plan.bu * (kept("handle_velocity") - vu)
        elif name == "intended_position_m":
            out[name] = np.broadcast_to(plan.mu * xu, (plan.n_runs, plan.n_ticks)).copy()
        else:
            out[name] = kept(name)
    return out


def _trace(plan: _Plan, run: _Run) -> Trace:
    return Trace(
        time_s=np.arange(plan.n_ticks) * (1.0 / plan.rate_hz),
        signals=run.signals,
        lam=np.array([c.lam for c in plan.controllers]),
        names=plan.names,
        fault=run.fault,
        fault_tick=run.fault_tick,
        saturated_ticks=run.saturated_ticks,
        dissipated_j=run.dissipated_j,
        wall_m=plan.xw,
        hold_start_s=plan.hold_start_s,
        rate_hz=plan.rate_hz,
        force_limit_n=float(plan.force_limit_n),
    )
