"""When a contact run is stable, and how an unstable one failed.

Applied to the runs of :func:`sysid.teleoperation.simulate.simulate`; the sweeps of stable gains that use it
are in :mod:`sysid.teleoperation.gain_sweep`, the linear loop's prediction to compare with in
:mod:`sysid.teleoperation.internal_loop`.

Stability criterion (:func:`contact_stable`)
--------------------------------------------
After the hand's path has stopped, the impact transient gets ``settle_s`` = 0.5 s. Over the rest of
the run (the *window*) a contact is stable when both hold:

1. contact is kept: the slave never separates from the wall by more than ``gap_tol_m`` = 20 um
   (twenty encoder counts: a visible bounce; sub-micron separations while pressing with a few
   millinewtons at high gain are sensor-noise jitter, not a lost contact), and
2. the oscillation has decayed: the rms of the slave position above 20 Hz over the last 0.25 s is
   below ``osc_tol_m`` = 3 um, and it is not growing: not more than twice its rms over the first
   0.25 s of the window (unless it is below 0.2 um, the floor set by sensor-noise jitter), and
3. the loop is in force: the master's motor never reaches its force limit in the window (within
   1 %). A loop that has run away statically (a cancellation filter that over-predicts the master's
   static compliance, :func:`sysid.teleoperation.internal_loop.lambda_max_from_response` at DC) ends pressed and quiet,
   held by a saturated motor: (1) and (2) alone would call it stable.

An unstable contact loop grows until the motor saturates and the slave bounces (millimetres), so
clearly unstable runs fail (1) by two orders of magnitude; a clearly stable one decays to the
noise floor (well below 1 um). Near the limit the decay is slow, and (2) asks that the impact's
ringing (tens of um) fall by an order of magnitude within 0.5-1.5 s: a damping ratio of the
dominant pole of ~0.005 or more.

What the unilateral wall adds to the linear analysis
----------------------------------------------------
With ``bilateral=True`` (a wall that also pulls: the plant of :mod:`sysid.teleoperation.internal_loop`) the
simulated limits
of all five compensators agree with the Nyquist predictions within ~10 %. With the real, unilateral
wall a second limit appears that no linear loop shows: at the strike, lam times the impact force
(~2 N at 30 mm/s) saturates the motor at its 20 N limit and kicks the master and hand back by
millimetres; the slave is pulled off the wall and strikes again (make-and-break, the paper's Sec. 2
momentum argument). On the bundled testbed this caps every compensator near lam ~ 10-17 whatever
its linear limit. :func:`failure_of` tells the two apart in a sweep: the first unstable run of the
standard controller and of ``damping`` oscillates near the Nyquist crossing (71 Hz, predicted 74),
that of ``cancellation``, ``command_filter`` and ``force_filter`` loses contact at 5-7 Hz.

The bounce is a momentum limit: with a slave four times lighter on a wall four times softer (the
same contact mode, so the linear loop moves by under 3 %) the cancellation's simulated limit
roughly doubles (tests/teleoperation/test_simulate.py). Cancellation cannot remove it without cancelling the
master's response in the hand's band (below ~40 Hz), and there the loop gain is of order lam
(lam kp |Gf| ~ 1.3 lam at the 3 Hz mode): a model of that band good enough to help is the hand
itself, which changes with the grip, and every such model tried (the full model with a design
hand, high-passed or partial) lost its worst-case Nyquist limit over the grips to lam 1-7.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sysid.errors import ParameterError
from sysid.trace import Trace

__all__ = ["CRITERION_SPAN_S", "CRITERION_TEXT", "GAP_TOL_M", "GROWTH_FACTOR", "GROWTH_FLOOR_M", "OSC_BAND_HZ",
           "OSC_TOL_M", "OSC_WINDOW_S", "SATURATION_SHARE", "SETTLE_S", "ContactVerdict", "Failure",
           "contact_stable", "dominant_frequency_hz", "failure_of"]

SETTLE_S = 0.5


GAP_TOL_M = 20e-6


OSC_TOL_M = 3e-6


OSC_BAND_HZ = 20.0


OSC_WINDOW_S = 0.25


GROWTH_FACTOR = 2.0


GROWTH_FLOOR_M = 0.2e-6


SATURATION_SHARE = 0.99  # |Ff| at or above this share of the force limit counts as saturated


CRITERION_SPAN_S = SETTLE_S + 2 * OSC_WINDOW_S  # what a run needs after the hold starts


@dataclass(frozen=True)
class ContactVerdict:
    """Per run of a batch: the criterion's two measures and the verdict."""

    stable: np.ndarray  # bool
    max_gap_m: np.ndarray  # largest separation from the wall in the window
    oscillation_rms_m: np.ndarray  # slave position rms above 20 Hz over the last 0.25 s
    window_s: tuple
    saturated_share: np.ndarray  # share of the window's ticks with the master motor at its limit
    criterion: str = field(default="")
    gap_tol_m: float = GAP_TOL_M  # the contact clause's tolerance the verdict was computed with


CRITERION_TEXT = (
    f"stable if, from {SETTLE_S} s after the hand's path stops to the end of the run, the slave never "
    f"separates from the wall by more than {GAP_TOL_M * 1e6:.0f} um (contact kept) and the rms of its "
    f"position above {OSC_BAND_HZ:.0f} Hz over the last {OSC_WINDOW_S} s is below {OSC_TOL_M * 1e6:.0f} um "
    f"and not above {GROWTH_FACTOR:g}x its rms over the window's first {OSC_WINDOW_S} s (unless below "
    f"{GROWTH_FLOOR_M * 1e6:.1f} um) (the impact's oscillation has decayed, and is not growing), and the "
    f"master's motor never reaches {SATURATION_SHARE:.0%} of its force limit in that window (the loop "
    f"is in force, not held by saturation)"
)


def contact_stable(trace: Trace, *, settle_s: float = SETTLE_S, gap_tol_m: float = GAP_TOL_M,
                   osc_tol_m: float = OSC_TOL_M) -> ContactVerdict:
    """Apply the stability criterion of the module docstring to each run of a contact trace."""
    from scipy.signal import butter, sosfiltfilt

    if "feedback_force_n" not in trace.signals or "slave_position_m" not in trace.signals:
        raise ParameterError("the criterion needs slave_position_m and feedback_force_n recorded")
    if not np.isfinite(trace.hold_start_s):
        raise ParameterError(f"the trace's hold_start_s = {trace.hold_start_s} does not say when the hand's path "
                             "stops; the criterion's window starts from it")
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
    ff = np.abs(trace["feedback_force_n"][:, i0:])
    sat_share = np.mean(~(ff < SATURATION_SHARE * trace.force_limit_n), axis=1)  # NaN counts as saturated
    stable = (ok_num & (max_gap <= gap_tol_m) & (osc <= osc_tol_m) & ~growing & ~trace.fault
              & (sat_share == 0))
    return ContactVerdict(stable=stable, max_gap_m=np.where(ok_num, max_gap, np.inf),
                          oscillation_rms_m=np.where(ok_num, osc, np.inf), window_s=(t0, n / fs),
                          criterion=CRITERION_TEXT, saturated_share=sat_share, gap_tol_m=gap_tol_m)


@dataclass(frozen=True)
class Failure:
    """How the first unstable run of a compensator's sweep failed (see :func:`failure_of`)."""

    lam: float  # the first unstable gain of the grid
    mode: str  # "contact lost", "oscillating", "motor saturated" or "safe state"
    frequency_hz: float  # dominant frequency of the slave's motion in the criterion's window
    max_gap_m: float
    oscillation_rms_m: float
    saturated_share: float


def dominant_frequency_hz(x: np.ndarray, fs_hz: float, *, f_min_hz: float = 1.0) -> float:
    """Frequency of the largest peak above ``f_min_hz`` of a Hann-windowed, detrended record [Hz].

    Notes
    -----
    The resolution is fs/len(x) (2 Hz over a 0.5 s window); nan for a constant or non-finite record.
    """
    x = np.asarray(x, dtype=float)
    if x.size < 8 or not np.all(np.isfinite(x)):
        return float("nan")
    t = np.arange(x.size)
    x = x - np.polyval(np.polyfit(t, x, 1), t)
    X = np.abs(np.fft.rfft(x * np.hanning(x.size)))
    f = np.fft.rfftfreq(x.size, 1.0 / fs_hz)
    band = f >= f_min_hz
    if not np.any(X[band] > 0):
        return float("nan")
    return float(f[band][np.argmax(X[band])])


def failure_of(trace: Trace, verdict: ContactVerdict, i: int) -> Failure:
    """Classify run ``i`` of a contact trace that the criterion called unstable.

    Notes
    -----
    The mode names the first clause that failed, in the order a user would look for them: the
    safe state (a fault), the contact lost (make-and-break, the unilateral wall's own limit), the
    motor saturated with the contact kept (a static runaway), else an oscillation that has not
    decayed. The dominant frequency of the slave's motion over the criterion's window says which
    loop is to blame: near the Nyquist crossing of :func:`sysid.teleoperation.internal_loop.lambda_max` for the linear
    instability, at the hand's few hertz for the bouncing the linear loop does not model.
    """
    fs = trace.rate_hz
    i0 = int(np.ceil(verdict.window_s[0] * fs))
    gap, osc = float(verdict.max_gap_m[i]), float(verdict.oscillation_rms_m[i])
    sat = float(verdict.saturated_share[i])
    if trace.fault[i]:
        mode = "safe state"
    elif not gap <= verdict.gap_tol_m:
        mode = "contact lost"
    elif sat > 0:
        mode = "motor saturated"
    else:
        mode = "oscillating"
    f = dominant_frequency_hz(trace["slave_position_m"][i, i0:], fs)
    return Failure(float(trace.lam[i]), mode, f, gap, osc, sat)

