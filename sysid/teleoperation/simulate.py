"""The teleoperator in closed loop: master with the hand, PD-servoed slave, unilateral wall, controller.

Plant (integrated exactly between servo ticks)
-----------------------------------------------
* Master with the hand: state [xm, vm, xh, vh], inputs [Ff, xu, vu] (:meth:`FullModel.state_space`).
  Over each period T the motor force is held (ZOH) and the hand's anchor (the user's intended
  path) is held at its value at the middle of the period (second-order accurate for a smooth path),
  so x[k+1] = Ad x[k] + Bd u[k] with (Ad, Bd) = the exact ZOH matrices (one matrix exponential).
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
  ``loop.delay_samples`` ticks after the measurements they were computed from (:mod:`sysid.teleoperation.internal_loop`).

Everything is vectorised over a batch (e.g. every force gain and compensator of a sweep at once):
the Python loop runs over ticks only. A batch of one runs instead through :mod:`sysid.teleoperation.scalar_loop`,
the same arithmetic on Python floats with the controller inlined (bit-identical to calling
:meth:`Controller.step`; about 3 us per tick against ~130 us for a batch tick). The plant's ZOH
matrices and the path are computed once per (testbed, scenario, mu) and re-used.

The user's intended path (:class:`ContactScenario`)
---------------------------------------------------
The hand's anchor starts ``start_gap_m`` (in slave coordinates) before the wall, accelerates to
``approach_speed_m_s`` (raised-cosine velocity ramp of ``ramp_s``), strikes the wall, and stops
``press_depth_m`` beyond it (press), then holds until ``duration_s``. The master, hand and slave
start at rest on the path. :class:`TrackingScenario` is a free-space sinusoid for transparency.

The stability criterion, the sweeps of stable gains and the transparency figures built on these
runs are in :mod:`sysid.teleoperation.gain_sweep`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from sysid.errors import ParameterError
from sysid.sampled import zoh_matrices
from sysid.teleoperation.compensators import Compensation
from sysid.teleoperation.controller import Controller
from sysid.teleoperation.plant import (
    advance_slave,
    always_contact,
    quantize,
    slave_matrices,
    wall_contact,
)
from sysid.teleoperation.scenarios import ContactScenario
from sysid.testbed import Testbed
from sysid.trace import TRACE_SIGNALS, Trace


@lru_cache(maxsize=4)
def _discretised(testbed: Testbed, scenario, n: int, T: float, mu: float, substeps: int) -> tuple:
    """What a run needs of the plant and the path, computed once per (testbed, scenario, rate, mu):
    (t, xu, vu_mid, Ad, Bd, drive, slave matrices over T and over T/substeps), read-only arrays.

    Notes
    -----
    Master with the hand: exact ZOH matrices (Ad, Bd) over T. The hand's anchor is held at its
    value at the middle of each period, so the path's part of x[k+1] is
    drive[:, k] = Bd[:, 1] xu(kT + T/2) + Bd[:, 2] vu(kT + T/2), in master coordinates (/ mu).
    Memoised (the inputs are frozen dataclasses and floats): a sweep, the transparency runs and
    repeated single runs re-use one matrix exponential per mode rather than five per call.
    """
    sl, env = testbed.slave, testbed.environment
    A, B, _, _ = testbed.master_model().state_space()
    Ad, Bd = zoh_matrices(A, B, T)
    t = np.arange(n) * T
    xw = env.position
    xu, _ = scenario.path(t, xw)
    xu_mid, vu_mid = scenario.path(t + 0.5 * T, xw)
    xu, xu_mid, vu_mid = xu / mu, xu_mid / mu, vu_mid / mu  # the anchor in master coordinates
    drive = (np.outer(Bd[:, 1], xu_mid) + np.outer(Bd[:, 2], vu_mid))  # (4, n)
    ms, ke, be = sl.mass, env.stiffness, env.damping
    mats = slave_matrices(ms, ke, be, T)
    sub_mats = slave_matrices(ms, ke, be, T / substeps)
    out = (t, xu, vu_mid, Ad, Bd, drive, *mats, *sub_mats)
    for a in out:
        a.flags.writeable = False
    return out[:6] + (out[6:8], out[8:10])


def simulate(
    testbed: Testbed,
    *,
    lam,
    compensation=Compensation(),
    mu: float = 1.0,
    scenario=ContactScenario(),
    rng: np.random.Generator | None = None,
    names=None,
    record=TRACE_SIGNALS,
    substeps: int = 8,
    fault_at_tick: int | None = None,
    bilateral: bool = False,
    progress=None,
    _reference_loop: bool = False,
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
        e.g. the tracking and the contact runs of :func:`sysid.teleoperation.gain_sweep.transparency` in one batch.
    rng : numpy Generator
        Source of sensor and actuator noise (required when the testbed has noise).
    record : sequence of signal names
        Which of :data:`TRACE_SIGNALS` to keep (a sweep keeps only what the criterion needs).
    substeps : int
        Sub-steps of a period in which the contact mode switches.
    fault_at_tick : int, optional
        Inject a NaN into the force sensor reading at this tick (to exercise the safe state).
    bilateral : bool
        A wall that pulls as well as pushes (always in contact): the linear plant of
        :mod:`sysid.teleoperation.internal_loop`, for checking the simulation against the linear analysis.
    progress : callable, optional
        Called with the number of ticks done, every few hundred ticks.
    _reference_loop : bool
        For a batch of one, run the reference loop that calls :meth:`Controller.step` each tick
        instead of the inlined one of :mod:`sysid.teleoperation.scalar_loop` (the two are bit-identical; tests).

    Returns
    -------
    Trace
    """
    scens = list(scenario) if isinstance(scenario, (list, tuple)) else [scenario]
    for sc in scens:
        sc.check(for_criterion=False)
    if not np.isfinite(mu) or mu <= 0:
        raise ParameterError(f"{mu=} must be positive")
    if substeps < 1:
        raise ParameterError(f"{substeps=} must be at least 1")
    unknown = set(record) - set(TRACE_SIGNALS)
    if unknown:
        raise ParameterError(f"unknown trace signals {sorted(unknown)}; known: {', '.join(TRACE_SIGNALS)}")
    lam_arr = np.atleast_1d(np.asarray(lam, dtype=float))
    comps = [compensation] if isinstance(compensation, Compensation) else list(compensation)
    n_batch = max(lam_arr.size, len(comps))
    lam_arr = np.broadcast_to(lam_arr, (n_batch,)).copy()
    if len(comps) == 1:
        comps = comps * n_batch
    if len(comps) != n_batch:
        raise ParameterError(f"lam ({lam_arr.size}) and compensation ({len(comps)}) sizes differ")
    if len(scens) not in (1, n_batch):
        raise ParameterError(f"{len(scens)} scenarios for a batch of {n_batch} runs: give one, or one per run")
    m, sl, env, loop = testbed.master, testbed.slave, testbed.environment, testbed.loop
    noisy = m.actuator_noise > 0 or sl.force_sensor_noise > 0
    if noisy and rng is None:
        raise ParameterError("simulate needs an rng for the testbed's sensor and actuator noise")

    fs = loop.rate_hz
    T = 1.0 / fs
    n = int(round(scens[0].duration_s * fs))
    if any(int(round(sc.duration_s * fs)) != n for sc in scens):
        raise ParameterError("the scenarios of one batch must have the same duration_s")
    d = loop.delay_samples
    if n_batch == 1:  # one run: the same loop on Python floats, several times faster
        ctrl = Controller.from_testbed(testbed, lam=float(lam_arr[0]), mu=mu, compensation=comps[0])
    else:
        ctrl = Controller.from_testbed(testbed, lam=lam_arr, mu=mu, compensation=comps)

    xw = env.position
    t, xu, vu_mid, Ad, Bd, drive, mats, sub_mats = _discretised(testbed, scens[0], n, T, mu, substeps)
    if len(set(scens)) > 1:  # per run: path (n, batch) and drive (n, 4, batch)
        parts = [_discretised(testbed, sc, n, T, mu, substeps) for sc in scens]
        xu, vu_mid = np.stack([q[1] for q in parts], axis=1), np.stack([q[2] for q in parts], axis=1)
        drive_t = np.stack([q[5].T for q in parts], axis=2)
    else:
        drive_t = drive.T[:, :, None]  # drive_t[k] = drive[:, k:k+1]
    bF = Bd[:, 0:1]
    X = np.zeros((4, n_batch))
    X[0] = X[2] = xu[0]
    ku, bu = testbed.user.stiffness, testbed.user.damping
    ms, ke, be = sl.mass, env.stiffness, env.damping
    # Slave: state relative to the wall, starting at rest on the commanded path.
    p = np.broadcast_to(mu * xu[0] - xw, (n_batch,)).astype(float)
    v = np.zeros(n_batch)
    Z = np.empty((3, n_batch))

    # Common random numbers: every run of a batch sees the same noise sequences, so a run's result
    # does not depend on which other runs share its batch (a sweep compares gains and compensators
    # under one disturbance, and a single run equals the same run inside any batch).
    sensor_noise = (np.broadcast_to(sl.force_sensor_noise * rng.standard_normal((n, 1)), (n, n_batch))
                    if sl.force_sensor_noise > 0 else None)
    act_noise = (np.broadcast_to(m.actuator_noise * rng.standard_normal((n, 1)), (n, n_batch))
                 if m.actuator_noise > 0 else None)

    enc_m, enc_s, dac, flim = m.encoder_resolution, sl.encoder_resolution, m.force_resolution, m.force_limit
    contact_of = always_contact if bilateral else wall_contact
    if n_batch == 1 and _reference_loop:
        from sysid.teleoperation.scalar_loop import reference_loop

        out, _, _ = reference_loop(
            ctrl, n, d, Ad, Bd, drive, xu, vu_mid, X[:, 0], float(p[0]), mats, sub_mats, substeps, ke, be, xw,
            ku, bu, mu, enc_m, enc_s, dac, flim, sensor_noise, act_noise, fault_at_tick, bilateral, record, progress,
        )
        st = ctrl.state
        fault, fault_tick, sat = st.fault, st.fault_tick, st.saturated_ticks
        n_loop = 0
    elif n_batch == 1:
        from sysid.teleoperation.scalar_loop import run_single

        out, fault, fault_tick, sat = run_single(
            ctrl, n, Ad, Bd, drive, xu, vu_mid, X[:, 0], float(p[0]), mats, sub_mats, substeps, ke, be, xw,
            ku, bu, mu, enc_m, enc_s, dac, flim, sensor_noise, act_noise, fault_at_tick, bilateral, record, progress,
        )
        n_loop = 0
    else:
        n_loop = n
        out = {name: np.empty((n_batch, n)) for name in record}
        rec = out.get
        fifo_F = [np.zeros(n_batch) for _ in range(d)]
        fifo_u = [np.zeros(n_batch) for _ in range(d)]
    for k in range(n_loop):
        xm_true = X[0]
        xs_true = p + xw
        if k == 0:
            in_contact = contact_of(p, v, ke, be)
        Fc = np.where(in_contact, ke * p + be * v, 0.0)
        Fs = Fc + sensor_noise[k] if sensor_noise is not None else Fc
        if fault_at_tick is not None and k == fault_at_tick:
            Fs = np.full(n_batch, np.nan)
        cmd = ctrl.step((quantize(xm_true, enc_m), quantize(xs_true, enc_s), Fs))
        if d:
            F_app = fifo_F.pop(0)
            fifo_F.append(cmd.master_force_n)
            u_app = fifo_u.pop(0)
            fifo_u.append(cmd.slave_force_n)
        else:
            F_app, u_app = cmd.master_force_n, cmd.slave_force_n
        F_act = np.minimum(np.maximum(quantize(F_app, dac), -flim), flim)  # np.clip's values, faster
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
        # Advance the plant over [kT, (k+1)T).
        X = Ad @ X + bF * F_act + drive_t[k]
        Z[0], Z[1], Z[2] = p, v, u_app
        p1, v1 = advance_slave(Z, in_contact, mats)
        next_contact = contact_of(p1, v1, ke, be)
        switched = next_contact != in_contact
        if switched.any():
            idx = np.nonzero(switched)[0]
            Zs = Z[:, idx]
            for _ in range(substeps):
                Zs[:2] = advance_slave(Zs, contact_of(Zs[0], Zs[1], ke, be), sub_mats)
            p1[idx], v1[idx] = Zs[0], Zs[1]
            next_contact[idx] = contact_of(Zs[0], Zs[1], ke, be)
        p, v, in_contact = p1, v1, next_contact  # the mode of the next period, from the same values
        if progress is not None and (k + 1) % 500 == 0:
            progress(500)
    if progress is not None and n % 500:
        progress(n % 500)
    if n_loop:
        st = ctrl.state
        fault, fault_tick, sat = st.fault, st.fault_tick, st.saturated_ticks
    return Trace(
        time_s=t.copy(),
        signals=out,
        lam=lam_arr,
        names=tuple(names) if names is not None else tuple("" for _ in range(n_batch)),
        fault=np.atleast_1d(np.asarray(fault)).copy(),
        fault_tick=np.atleast_1d(np.asarray(fault_tick)).copy(),
        saturated_ticks=np.atleast_1d(np.asarray(sat)).copy(),
        wall_m=xw,
        hold_start_s=max(getattr(sc, "hold_start_s", 0.0) for sc in scens),
        rate_hz=fs,
        force_limit_n=float(testbed.master.force_limit),
    )

