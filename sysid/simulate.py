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
  ``loop.delay_samples`` ticks after the measurements they were computed from (:mod:`sysid.loop`).

Everything is vectorised over a batch (e.g. every force gain and compensator of a sweep at once):
the Python loop runs over ticks only.

The user's intended path (:class:`ContactScenario`)
---------------------------------------------------
The hand's anchor starts ``start_gap_m`` (in slave coordinates) before the wall, accelerates to
``approach_speed_m_s`` (raised-cosine velocity ramp of ``ramp_s``), strikes the wall, and stops
``press_depth_m`` beyond it (press), then holds until ``duration_s``. The master, hand and slave
start at rest on the path. :class:`TrackingScenario` is a free-space sinusoid for transparency.

Stability criterion (:func:`contact_stable`)
--------------------------------------------
After the hand's path has stopped, the impact transient gets ``settle_s`` = 0.5 s. Over the rest of
the run (the *window*) a contact is stable when both hold:

1. contact is kept: the slave never separates from the wall by more than ``gap_tol_m`` = 20 um
   (twenty encoder counts: a visible bounce; sub-micron separations while pressing with a few
   millinewtons at high gain are sensor-noise jitter, not a lost contact), and
2. the oscillation has decayed: the rms of the slave position above 20 Hz over the last 0.25 s is
   below ``osc_tol_m`` = 3 um, and it is not growing: not more than twice its rms over the first
   0.25 s of the window (unless it is below 0.2 um, the floor set by sensor-noise jitter).

An unstable contact loop grows until the motor saturates and the slave bounces (millimetres), so
clearly unstable runs fail (1) by two orders of magnitude; a clearly stable one decays to the
noise floor (well below 1 um). Near the limit the decay is slow, and (2) asks that the impact's
ringing (tens of um) fall by an order of magnitude within 0.5-1.5 s: a damping ratio of the
dominant pole of ~0.005 or more.

What the unilateral wall adds to the linear analysis
----------------------------------------------------
With ``bilateral=True`` (a wall that also pulls: the plant of :mod:`sysid.loop`) the simulated limits
of all five compensators agree with the Nyquist predictions within ~10 %. With the real, unilateral
wall a second limit appears that no linear loop shows: at the strike, lam times the impact force
(~2 N at 30 mm/s) saturates the motor at its 20 N limit and kicks the master and hand back by
millimetres; the slave is pulled off the wall and strikes again (make-and-break, the paper's Sec. 2
momentum argument). On the bundled testbed this caps every compensator near lam ~ 10-17 whatever
its linear limit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .controller import Controller
from .errors import ParameterError
from .loop import Compensation
from .testbed import Testbed, zoh_matrices

SETTLE_S = 0.5
GAP_TOL_M = 20e-6
OSC_TOL_M = 3e-6
OSC_BAND_HZ = 20.0
OSC_WINDOW_S = 0.25
GROWTH_FACTOR = 2.0
GROWTH_FLOOR_M = 0.2e-6


@dataclass(frozen=True)
class ContactScenario:
    """Approach, strike, press and hold (slave coordinates; the master path is this / mu)."""

    start_gap_m: float = 0.002
    approach_speed_m_s: float = 0.03
    press_depth_m: float = 0.02
    ramp_s: float = 0.02
    duration_s: float = 2.0

    def check(self, *, for_criterion: bool = True) -> None:
        """Refuse non-positive values; with ``for_criterion``, a run too short for the criterion."""
        for name in ("start_gap_m", "approach_speed_m_s", "press_depth_m", "ramp_s", "duration_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"scenario {name}={v!r} must be positive")
        if for_criterion and not self.long_enough:
            raise ParameterError(
                f"scenario duration_s={self.duration_s} s is too short: the hold starts at "
                f"{self.hold_start_s:.3f} s and the criterion needs {SETTLE_S + 2 * OSC_WINDOW_S} s more"
            )

    @property
    def long_enough(self) -> bool:
        """Whether the run leaves the criterion its window after the hold starts."""
        return self.hold_start_s + SETTLE_S + 2 * OSC_WINDOW_S <= self.duration_s

    @property
    def distance_m(self) -> float:
        return self.start_gap_m + self.press_depth_m

    @property
    def hold_start_s(self) -> float:
        """When the hand's anchor stops (the ramps cover v*ramp/2 each, the cruise the rest)."""
        v, r = self.approach_speed_m_s, self.ramp_s
        cruise = max(self.distance_m - v * r, 0.0) / v
        return 2 * r + cruise

    def path(self, t_s: np.ndarray, wall_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Anchor position and velocity (slave coordinates) at the times ``t_s``."""
        v, r = self.approach_speed_m_s, self.ramp_s
        D = self.distance_m
        if D < v * r:  # too short to reach full speed: scale the speed down
            v = D / r
        t_cruise = max(D - v * r, 0.0) / v
        t1, t2, t3 = r, r + t_cruise, 2 * r + t_cruise
        t = np.asarray(t_s, dtype=float)
        vel = np.where(
            t < t1,
            0.5 * v * (1 - np.cos(np.pi * np.clip(t, 0, None) / r)),
            np.where(t < t2, v, np.where(t < t3, 0.5 * v * (1 + np.cos(np.pi * (t - t2) / r)), 0.0)),
        )
        # Closed-form integral of the velocity profile.
        tc = np.clip(t, 0, t1)
        pos = 0.5 * v * (tc - r / np.pi * np.sin(np.pi * tc / r))
        pos = pos + v * np.clip(t - t1, 0, t_cruise)
        td = np.clip(t - t2, 0, r)
        pos = pos + 0.5 * v * (td + r / np.pi * np.sin(np.pi * td / r))
        return wall_m - self.start_gap_m + pos, vel


@dataclass(frozen=True)
class TrackingScenario:
    """Free-space sinusoid of the hand's anchor (the wall is out of reach) for transparency."""

    frequency_hz: float = 2.0
    amplitude_m: float = 0.005
    duration_s: float = 2.0

    def check(self, *, for_criterion: bool = False) -> None:
        for name in ("frequency_hz", "amplitude_m", "duration_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"scenario {name}={v!r} must be positive")

    def path(self, t_s, wall_m):
        w = 2 * np.pi * self.frequency_hz
        t = np.asarray(t_s, dtype=float)
        # Start from rest: the amplitude ramps in over the first period (raised cosine).
        T0 = 1.0 / self.frequency_hz
        env = np.where(t < T0, 0.5 * (1 - np.cos(np.pi * np.clip(t, 0, None) / T0)), 1.0)
        denv = np.where(t < T0, 0.5 * np.pi / T0 * np.sin(np.pi * np.clip(t, 0, None) / T0), 0.0)
        base = wall_m - 0.05  # 5 cm away from the wall
        x = base + self.amplitude_m * env * np.sin(w * t)
        v = self.amplitude_m * (denv * np.sin(w * t) + env * w * np.cos(w * t))
        return x, v


TRACE_SIGNALS = (
    "master_position_m",
    "handle_position_m",
    "slave_position_m",
    "slave_command_m",
    "sensed_force_n",
    "feedback_force_n",
    "contact_force_n",
    "hand_force_n",
    "cancel_estimate_m",
    "intended_position_m",
)


@dataclass(frozen=True)
class Trace:
    """A batch of closed-loop runs: time [s] and, per signal, an array (batch, n_ticks).

    ``master_position_m``/``slave_position_m`` are the true positions at kT (the controller saw them
    quantised); ``sensed_force_n`` is the force sensor reading, ``feedback_force_n`` the master
    force actually applied over [kT, (k+1)T), ``contact_force_n`` the true wall force,
    ``hand_force_n`` the force of the hand on the handle (what the user feels), ``intended_position_m``
    the hand's anchor in slave coordinates.
    """

    time_s: np.ndarray
    signals: dict
    lam: np.ndarray
    names: tuple
    fault: np.ndarray
    fault_tick: np.ndarray
    saturated_ticks: np.ndarray
    wall_m: float
    hold_start_s: float
    rate_hz: float

    def __getitem__(self, key: str) -> np.ndarray:
        return self.signals[key]


def _slave_matrices(ms, ke, be, h):
    """[[Phi | Gamma]] (2 x 3) of each contact mode over h: [p, v](t+h) = M @ [p, v, u](t)."""
    Af = np.array([[0.0, 1.0], [0.0, 0.0]])
    Ac = np.array([[0.0, 1.0], [-ke / ms, -be / ms]])
    B = np.array([[0.0], [1.0 / ms]])
    Mf = np.hstack(zoh_matrices(Af, B, h))
    Mc = np.hstack(zoh_matrices(Ac, B, h))
    return Mf, Mc


def _advance_slave(Z, in_contact, mats):
    """One exact step of each mode for Z = [p, v, u] (3, n) (state relative to the wall), chosen
    per element; returns [p, v] (2, n)."""
    Mf, Mc = mats
    return np.where(in_contact, Mc @ Z, Mf @ Z)


def _contact(p, v, ke, be):
    return (p > 0) & (ke * p + be * v > 0)


def _always(p, v, ke, be):
    return np.ones(np.shape(p), dtype=bool)


def _quantize(x, step):
    return x if step <= 0 else step * np.round(x / step)


def _loop_scalar(ctrl, n, d, Ad, Bd, drive, xu, vu_mid, X0, p, mats, sub_mats, substeps, ke, be, xw, ku, bu, mu,
                 enc_m, enc_s, dac, flim, sensor_noise, act_noise, fault_at_tick, bilateral, record, progress):
    """The tick loop of :func:`simulate` for a batch of one, on Python floats (same operations)."""
    a = Ad.tolist()
    bF = Bd[:, 0].tolist()
    dr = [drive[i].tolist() for i in range(4)]
    x0, x1, x2, x3 = (float(v) for v in X0)
    v = 0.0
    (f00, f01, f02), (f10, f11, f12) = mats[0].tolist()
    (c00, c01, c02), (c10, c11, c12) = mats[1].tolist()
    sn = sensor_noise[:, 0].tolist() if sensor_noise is not None else None
    an = act_noise[:, 0].tolist() if act_noise is not None else None
    fifo_F, fifo_u = [0.0] * d, [0.0] * d
    keep = {name: [] for name in record}
    r_xm, r_xh, r_xs, r_xc, r_fs, r_ff, r_fc, r_hand, r_hat, r_xu = (
        keep.get(nm) for nm in TRACE_SIGNALS)
    step = ctrl.step
    xu_l, vu_l = xu.tolist(), vu_mid.tolist()

    def q(x, res):
        return res * round(x / res) if res > 0 else x

    for k in range(n):
        inc = bilateral or (p > 0 and ke * p + be * v > 0)
        Fc = ke * p + be * v if inc else 0.0
        Fs = Fc + sn[k] if sn is not None else Fc
        if fault_at_tick is not None and k == fault_at_tick:
            Fs = float("nan")
        cmd = step((q(x0, enc_m), q(p + xw, enc_s), Fs))
        if d:
            F_app = fifo_F.pop(0)
            fifo_F.append(cmd.master_force_n)
            u_app = fifo_u.pop(0)
            fifo_u.append(cmd.slave_force_n)
        else:
            F_app, u_app = cmd.master_force_n, cmd.slave_force_n
        F = q(F_app, dac)
        F = flim if F > flim else (-flim if F < -flim else F)
        if an is not None:
            F += an[k]
        if r_xm is not None:
            r_xm.append(x0)
        if r_xh is not None:
            r_xh.append(x2)
        if r_xs is not None:
            r_xs.append(p + xw)
        if r_xc is not None:
            r_xc.append(cmd.slave_command_m)
        if r_fs is not None:
            r_fs.append(Fs)
        if r_ff is not None:
            r_ff.append(F)
        if r_fc is not None:
            r_fc.append(Fc)
        if r_hand is not None:
            r_hand.append(ku * (x2 - xu_l[k]) + bu * (x3 - vu_l[k]))
        if r_hat is not None:
            r_hat.append(cmd.cancel_estimate_m)
        if r_xu is not None:
            r_xu.append(mu * xu_l[k])
        a0, a1, a2, a3 = a
        x0, x1, x2, x3 = (
            a0[0] * x0 + a0[1] * x1 + a0[2] * x2 + a0[3] * x3 + bF[0] * F + dr[0][k],
            a1[0] * x0 + a1[1] * x1 + a1[2] * x2 + a1[3] * x3 + bF[1] * F + dr[1][k],
            a2[0] * x0 + a2[1] * x1 + a2[2] * x2 + a2[3] * x3 + bF[2] * F + dr[2][k],
            a3[0] * x0 + a3[1] * x1 + a3[2] * x2 + a3[3] * x3 + bF[3] * F + dr[3][k],
        )
        if inc:
            p1, v1 = c00 * p + c01 * v + c02 * u_app, c10 * p + c11 * v + c12 * u_app
        else:
            p1, v1 = f00 * p + f01 * v + f02 * u_app, f10 * p + f11 * v + f12 * u_app
        if not bilateral and (p1 > 0 and ke * p1 + be * v1 > 0) != inc:
            Z = np.array([[p], [v], [u_app]])
            for _ in range(substeps):
                Z[:2] = _advance_slave(Z, _contact(Z[0], Z[1], ke, be), sub_mats)
            p1, v1 = float(Z[0, 0]), float(Z[1, 0])
        p, v = p1, v1
        if progress is not None and (k + 1) % 500 == 0:
            progress(500)
    out = {name: np.asarray(vals, dtype=float)[None, :] for name, vals in keep.items()}
    return out, p, v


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
    mats = _slave_matrices(ms, ke, be, T)
    sub_mats = _slave_matrices(ms, ke, be, T / substeps)
    out = (t, xu, vu_mid, Ad, Bd, drive, *mats, *sub_mats)
    for a in out:
        a.flags.writeable = False
    return out[:6] + (out[6:8], out[8:10])


def _run_scalar(ctrl, n, Ad, Bd, drive, xu, vu_mid, X0, p0, mats, sub_mats, substeps, ke, be, xw, ku, bu, mu,
                enc_m, enc_s, dac, flim, sensor_noise, act_noise, fault_at_tick, bilateral, record, progress):
    """A batch of one through :mod:`sysid.scalar_loop`; the trace signals as (1, n) arrays."""
    from . import scalar_loop

    sub_f, sub_c = sub_mats

    def substep(p, v, u):
        """The reference loop's sub-stepping on the same (3, 1) array and matrix products (so the
        same bits), choosing each sub-step's mode on floats instead of evaluating both modes."""
        Z = np.array([[p], [v], [u]])
        for _ in range(substeps):
            zp, zv = float(Z[0, 0]), float(Z[1, 0])
            Z[:2] = (sub_c if (zp > 0 and ke * zp + be * zv > 0) else sub_f) @ Z
        return float(Z[0, 0]), float(Z[1, 0])

    want = set(record)
    rec = [s for s in TRACE_SIGNALS if s in want and s not in ("hand_force_n", "intended_position_m")]
    if "hand_force_n" in want:
        rec += [s for s in ("handle_position_m", "_vh") if s not in rec]
    got, fault, fault_tick, sat = scalar_loop.run(
        ctrl, n=n, Ad=Ad, Bd=Bd, drive=drive, X0=X0, p0=p0, mats=mats, substep=substep, ke=ke, be=be, xw=xw,
        enc_m=enc_m, enc_s=enc_s, dac=dac, flim=flim,
        sensor_noise=None if sensor_noise is None else sensor_noise[:, 0],
        act_noise=None if act_noise is None else act_noise[:, 0],
        fault_at_tick=fault_at_tick, bilateral=bilateral, record=rec, progress=progress)
    arr = {name: np.array(vals, dtype=float) for name, vals in got.items()}
    out = {}
    for name in dict.fromkeys(record):
        if name == "hand_force_n":  # the reference loop's ku (x2 - xu[k]) + bu (x3 - vu[k]), elementwise
            x = ku * (arr["handle_position_m"] - xu) + bu * (arr["_vh"] - vu_mid)
        elif name == "intended_position_m":
            x = mu * xu
        else:
            x = arr[name]
        out[name] = x[None, :]
    return out, fault, fault_tick, sat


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
        Compensator of each run (:func:`sysid.controller.compensation_for`).
    mu : float
        Position scale.
    scenario : ContactScenario or TrackingScenario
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
        :mod:`sysid.loop`, for checking the simulation against the linear analysis.
    progress : callable, optional
        Called with the number of ticks done, every few hundred ticks.
    _reference_loop : bool
        For a batch of one, run the reference loop that calls :meth:`Controller.step` each tick
        instead of the inlined one of :mod:`sysid.scalar_loop` (the two are bit-identical; tests).

    Returns
    -------
    Trace
    """
    scenario.check(for_criterion=False)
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
    m, sl, env, loop = testbed.master, testbed.slave, testbed.environment, testbed.loop
    noisy = m.actuator_noise > 0 or sl.force_sensor_noise > 0
    if noisy and rng is None:
        raise ParameterError("simulate needs an rng for the testbed's sensor and actuator noise")

    fs = loop.rate_hz
    T = 1.0 / fs
    n = int(round(scenario.duration_s * fs))
    d = loop.delay_samples
    if n_batch == 1:  # one run: the same loop on Python floats, several times faster
        ctrl = Controller.from_testbed(testbed, lam=float(lam_arr[0]), mu=mu, compensation=comps[0])
    else:
        ctrl = Controller.from_testbed(testbed, lam=lam_arr, mu=mu, compensation=comps)

    xw = env.position
    t, xu, vu_mid, Ad, Bd, drive, mats, sub_mats = _discretised(testbed, scenario, n, T, mu, substeps)
    bF = Bd[:, 0:1]
    X = np.zeros((4, n_batch))
    X[0] = X[2] = xu[0]
    ku, bu = testbed.user.stiffness, testbed.user.damping
    ms, ke, be = sl.mass, env.stiffness, env.damping
    # Slave: state relative to the wall, starting at rest on the commanded path.
    p = np.full(n_batch, mu * xu[0] - xw)
    v = np.zeros(n_batch)
    Z = np.empty((3, n_batch))

    sensor_noise = sl.force_sensor_noise * rng.standard_normal((n, n_batch)) if sl.force_sensor_noise > 0 else None
    act_noise = m.actuator_noise * rng.standard_normal((n, n_batch)) if m.actuator_noise > 0 else None

    enc_m, enc_s, dac, flim = m.encoder_resolution, sl.encoder_resolution, m.force_resolution, m.force_limit
    contact_of = _always if bilateral else _contact
    if n_batch == 1 and _reference_loop:
        out, _, _ = _loop_scalar(
            ctrl, n, d, Ad, Bd, drive, xu, vu_mid, X[:, 0], float(p[0]), mats, sub_mats, substeps, ke, be, xw,
            ku, bu, mu, enc_m, enc_s, dac, flim, sensor_noise, act_noise, fault_at_tick, bilateral, record, progress,
        )
        st = ctrl.state
        fault, fault_tick, sat = st.fault, st.fault_tick, st.saturated_ticks
        n_loop = 0
    elif n_batch == 1:
        out, fault, fault_tick, sat = _run_scalar(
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
        in_contact = contact_of(p, v, ke, be)
        Fc = np.where(in_contact, ke * p + be * v, 0.0)
        Fs = Fc + sensor_noise[k] if sensor_noise is not None else Fc
        if fault_at_tick is not None and k == fault_at_tick:
            Fs = np.full(n_batch, np.nan)
        cmd = ctrl.step((_quantize(xm_true, enc_m), _quantize(xs_true, enc_s), Fs))
        if d:
            F_app = fifo_F.pop(0)
            fifo_F.append(cmd.master_force_n)
            u_app = fifo_u.pop(0)
            fifo_u.append(cmd.slave_force_n)
        else:
            F_app, u_app = cmd.master_force_n, cmd.slave_force_n
        F_act = np.clip(_quantize(F_app, dac), -flim, flim)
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
        X = Ad @ X + bF * F_act + drive[:, k : k + 1]
        Z[0], Z[1], Z[2] = p, v, u_app
        p1, v1 = _advance_slave(Z, in_contact, mats)
        switched = contact_of(p1, v1, ke, be) != in_contact
        if switched.any():
            idx = np.nonzero(switched)[0]
            Zs = Z[:, idx]
            for _ in range(substeps):
                Zs[:2] = _advance_slave(Zs, contact_of(Zs[0], Zs[1], ke, be), sub_mats)
            p1[idx], v1[idx] = Zs[0], Zs[1]
        p, v = p1, v1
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
        hold_start_s=getattr(scenario, "hold_start_s", 0.0),
        rate_hz=fs,
    )


@dataclass(frozen=True)
class ContactVerdict:
    """Per run of a batch: the criterion's two measures and the verdict."""

    stable: np.ndarray  # bool
    max_gap_m: np.ndarray  # largest separation from the wall in the window
    oscillation_rms_m: np.ndarray  # slave position rms above 20 Hz over the last 0.25 s
    window_s: tuple
    criterion: str = field(default="")


CRITERION_TEXT = (
    f"stable if, from {SETTLE_S} s after the hand's path stops to the end of the run, the slave never "
    f"separates from the wall by more than {GAP_TOL_M * 1e6:.0f} um (contact kept) and the rms of its "
    f"position above {OSC_BAND_HZ:.0f} Hz over the last {OSC_WINDOW_S} s is below {OSC_TOL_M * 1e6:.0f} um "
    f"and not above {GROWTH_FACTOR:g}x its rms over the window's first {OSC_WINDOW_S} s (unless below "
    f"{GROWTH_FLOOR_M * 1e6:.1f} um) (the impact's oscillation has decayed, and is not growing)"
)


def contact_stable(trace: Trace, *, settle_s: float = SETTLE_S, gap_tol_m: float = GAP_TOL_M,
                   osc_tol_m: float = OSC_TOL_M) -> ContactVerdict:
    """Apply the stability criterion of the module docstring to each run of a contact trace."""
    from scipy.signal import butter, sosfiltfilt

    xs = trace["slave_position_m"]
    fs = trace.rate_hz
    t0 = trace.hold_start_s + settle_s
    i0 = int(np.ceil(t0 * fs))
    n = xs.shape[1]
    if i0 >= n - int(OSC_WINDOW_S * fs):
        raise ParameterError(f"the run ({n / fs:.2f} s) is too short for the criterion's window from {t0:.2f} s")
    w = xs[:, i0:]
    ok_num = np.all(np.isfinite(w), axis=1)
    w = np.where(np.isfinite(w), w, 0.0)
    max_gap = np.max(trace.wall_m - w, axis=1)
    sos = butter(4, OSC_BAND_HZ, btype="highpass", fs=fs, output="sos")
    hp = sosfiltfilt(sos, w, axis=1)
    nw = int(OSC_WINDOW_S * fs)
    osc = np.sqrt(np.mean(hp[:, -nw:] ** 2, axis=1))
    osc0 = np.sqrt(np.mean(hp[:, nw // 4: nw // 4 + nw] ** 2, axis=1))  # past the filter's start transient
    growing = (osc > GROWTH_FACTOR * osc0) & (osc > GROWTH_FLOOR_M)
    stable = ok_num & (max_gap <= gap_tol_m) & (osc <= osc_tol_m) & ~growing & ~trace.fault
    return ContactVerdict(stable=stable, max_gap_m=np.where(ok_num, max_gap, np.inf),
                          oscillation_rms_m=np.where(ok_num, osc, np.inf), window_s=(t0, n / fs),
                          criterion=CRITERION_TEXT)


# ------------------------------------------------------------------------------------ sweeps


def reduced_from_truth(master) -> "ReducedModel":
    """The structural mode of the true Gf as a reduced model (the default cancellation model).

    Notes
    -----
    Gf(s) = sum over the two pole pairs of r/(s - p) + conj; the structural pair's term is
    (n1 s + n0)/(s^2 + c1 s + w^2) with n1 ~ 0 for light damping, so G_hat = 1/(m s^2 + b s + k)
    with m = 1/n0, b = c1/n0, k = w^2/n0 (paper Eq. 7: the mode the cancellation must capture).
    """
    from scipy.signal import residue

    from .models import ReducedModel

    num, den = master.tf()
    r, p, _ = residue(num, den)
    i = int(np.argmax(np.abs(p) * (p.imag > 0)))
    pi, ri = p[i], r[i]
    n0 = -2.0 * (ri * np.conj(pi)).real
    w2, c1 = abs(pi) ** 2, -2.0 * pi.real
    return ReducedModel(mass=float(1 / n0), damping=float(c1 / n0), stiffness=float(w2 / n0))


def tustin_ba(model, fs_hz: float) -> tuple:
    """(b, a) of the Tustin discretisation of G_hat = 1/(m s^2 + b s + k), as ``teleid export`` writes."""
    from scipy.signal import bilinear

    num, den = model.tf()
    b, a = bilinear(num, den, fs=fs_hz)
    return (b / a[0], a / a[0])


def predicted_limits(testbed: Testbed, compensations: dict, *, mu: float = 1.0) -> dict:
    """lambda_max of each named compensation from the linear loop (:func:`sysid.loop.lambda_max`),
    on the testbed's true master, with the same discrete delays and filters as the simulation."""
    from .loop import lambda_max

    master = testbed.master_model()
    return {name: lambda_max(master, testbed, mu=mu, compensation=c) for name, c in compensations.items()}


@dataclass(frozen=True)
class SweepResult:
    lam_grid: np.ndarray
    names: tuple
    stable: np.ndarray  # (n_compensators, n_lambda) bool
    max_gap_m: np.ndarray
    oscillation_rms_m: np.ndarray
    lambda_max: dict  # name -> largest grid gain below the first unstable one (nan: none stable)
    censored: dict  # name -> True when every gain of the grid was stable (the limit lies above)
    criterion: str


def sweep(
    testbed: Testbed,
    compensations: dict,
    lam_grid,
    *,
    mu: float = 1.0,
    scenario: ContactScenario = ContactScenario(),
    rng: np.random.Generator | None = None,
    bilateral: bool = False,
    progress=None,
) -> SweepResult:
    """Largest stable gain of each compensator: every (compensator, lambda) pair in one batch run.

    The simulated limit of a compensator is the largest grid gain below its first unstable one
    (:func:`contact_stable`); islands of stability above a failure do not count.
    """
    scenario.check(for_criterion=True)
    lam_grid = np.asarray(lam_grid, dtype=float)
    names = tuple(compensations)
    lam = np.tile(lam_grid, len(names))
    comps = [compensations[nm] for nm in names for _ in lam_grid]
    tr = simulate(testbed, lam=lam, compensation=comps, mu=mu, scenario=scenario, rng=rng,
                  record=("slave_position_m",), bilateral=bilateral, progress=progress)
    v = contact_stable(tr)
    shape = (len(names), lam_grid.size)
    stable = v.stable.reshape(shape)
    lmax, cens = {}, {}
    for i, nm in enumerate(names):
        bad = np.nonzero(~stable[i])[0]
        first = bad[0] if bad.size else lam_grid.size
        lmax[nm] = float(lam_grid[first - 1]) if first > 0 else float("nan")
        cens[nm] = bool(first == lam_grid.size)
    return SweepResult(lam_grid, names, stable, v.max_gap_m.reshape(shape), v.oscillation_rms_m.reshape(shape),
                       lmax, cens, v.criterion)


@dataclass(frozen=True)
class Transparency:
    """The price of a stabiliser at a common gain (see :func:`transparency`)."""

    tracking_rms_error_m: float
    tracking_rms_error_ratio: float  # rms error / rms of the master motion
    tracking_lag_s: float
    felt_hf_share: float  # hand force on the handle (after the master's mechanics)
    displayed_hf_share: float  # motor force Ff (what the controller displays)


def transparency(
    testbed: Testbed,
    compensations: dict,
    *,
    lam: float,
    mu: float = 1.0,
    tracking: TrackingScenario = TrackingScenario(),
    contact: ContactScenario = ContactScenario(),
    band_hz: float = 20.0,
) -> dict:
    """Free-space tracking and felt high-frequency force of each compensator at the gain ``lam``.

    Notes
    -----
    Runs on ``testbed.ideal()`` (no noise, no quantisation), so the figures measure the compensator,
    not the sensors.

    * Tracking: the hand's anchor moves as a 2 Hz sinusoid in free space; over the last whole
      periods, the rms of xs - mu xm (the slave's error in following the master) and the lag
      arg(X_m/X_s)/(2 pi f) of the 2 Hz Fourier coefficients.
    * Feel: in the contact scenario, over 0.3 s from the first touch, the energy above ``band_hz`` of
      the hand's force on the handle (what the user feels: ku (xh - xu) + bu (vh - vu)) divided by
      that of lam Fs, the contact force scaled by the gain (``felt_hf_share``); the same for the motor
      force Ff the controller displays (``displayed_hf_share``: 1 for a delay-only display). The
      paper's claim is that cancellation keeps these shares and the filters lose them.
    """
    names = tuple(compensations)
    comps = [compensations[nm] for nm in names]
    ideal = testbed.ideal()
    fs = testbed.loop.rate_hz
    tr = simulate(ideal, lam=np.full(len(names), lam), compensation=comps, mu=mu, scenario=tracking,
                  record=("master_position_m", "slave_position_m"))
    f0 = tracking.frequency_hz
    per = int(round(fs / f0))
    n_per = int((tracking.duration_s - 1.0 / f0) * f0) - 1
    if n_per < 1:
        raise ParameterError(f"tracking duration {tracking.duration_s} s leaves no whole period after the ramp")
    xs = tr["slave_position_m"][:, -n_per * per:]
    xr = mu * tr["master_position_m"][:, -n_per * per:]
    err = xs - xr
    err = err - err.mean(axis=1, keepdims=True)
    t = np.arange(xs.shape[1]) / fs
    ph = np.exp(-2j * np.pi * f0 * t)
    cs, cr = (xs * ph).sum(axis=1), (xr * ph).sum(axis=1)
    lag = np.angle(cr / cs) / (2 * np.pi * f0)
    rms_e = np.sqrt(np.mean(err**2, axis=1))
    rms_r = np.sqrt(np.mean((xr - xr.mean(axis=1, keepdims=True)) ** 2, axis=1))

    tc = simulate(ideal, lam=np.full(len(names), lam), compensation=comps, mu=mu, scenario=contact,
                  record=("contact_force_n", "hand_force_n", "feedback_force_n"))
    Fc = tc["contact_force_n"]
    share = np.full(len(names), np.nan)
    shown = np.full(len(names), np.nan)
    for i in range(len(names)):
        touch = np.nonzero(Fc[i] > 0)[0]
        if touch.size == 0:
            continue
        i0 = touch[0]
        i1 = min(i0 + int(0.3 * fs), Fc.shape[1])
        ref = lam * Fc[i, i0:i1]
        f = np.fft.rfftfreq(i1 - i0, 1 / fs)
        hf = f > band_hz

        def energy(x):
            return np.sum(np.abs(np.fft.rfft(x - x.mean()))[hf] ** 2)

        e_ref = energy(ref)
        if e_ref > 0:
            share[i] = energy(tc["hand_force_n"][i, i0:i1]) / e_ref
            shown[i] = energy(-tc["feedback_force_n"][i, i0:i1]) / e_ref
    return {
        nm: Transparency(float(rms_e[i]), float(rms_e[i] / rms_r[i]), float(lag[i]), float(share[i]), float(shown[i]))
        for i, nm in enumerate(names)
    }
