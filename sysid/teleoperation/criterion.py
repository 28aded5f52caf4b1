"""When a contact run is stable, and how an unstable one failed.

Applied to the runs of :func:`sysid.teleoperation.simulate.simulate`; the sweeps of stable gains that use it
are in :mod:`sysid.teleoperation.gain_sweep`, the linear loop's prediction to compare with in
:mod:`sysid.teleoperation.internal_loop`.

Stability criterion (:func:`contact_stable`)
--------------------------------------------
After the hand's path has stopped, the impact transient gets ``settle_s`` = 0.5 s. The rest of the
run is the *window*. The criterion is told the slowest frequency f_c at which the loop can grow: the
slowest Nyquist crossing the linear loop predicts for the compensators run
(:func:`sysid.teleoperation.gain_sweep.criterion_crossing_hz`; 40 Hz, the loop without
communication delay, when none is given). A delayed loop crosses at a few hertz, a gain just above
its limit grows by a few per cent per period, and the limit cycles a passivity controller holds
there wander in amplitude over a second or so, so the window must hold ``WINDOW_PERIODS`` = 16
periods of f_c (and at least 0.5 s); a sweep lengthens its runs to that. The slave's position is
high-passed at min(20 Hz, f_c / 2) (the *band*: above the hand's slow drift and the static press;
causally, from the hold on), and its *envelope* is its rms over successive periods of f_c. A
contact is stable when all hold:

1. contact is kept: the slave never separates from the wall by more than ``gap_tol_m`` = 20 um
   (twenty encoder counts: a visible bounce; sub-micron separations while pressing with a few
   millinewtons at high gain are sensor-noise jitter, not a lost contact);
2. the oscillation is not growing: the envelope's growth rate, the slope of a least-squares line
   through its logarithm over the window, is at most ``GROWTH_RATE_TOL_PER_S`` = 0.25 /s, or the
   growth is not significant (within three of the slope's standard errors, widened for the
   correlation of neighbouring periods) or not sustained (either half of the window grows by less
   than 0.25 /s), or the oscillation is below the growth floor: one count of the testbed's coarser
   encoder, or 0.2 um (sensor-noise jitter) without quantisation (:func:`growth_floor_m`);
3. the oscillation has decayed or is decaying: the band's rms over the window's last
   max(0.25 s, 4 periods of f_c) is below ``osc_tol_m`` = 3 um, or the envelope falls faster
   than 0.25 /s over the window and over its second half (a lightly damped stable loop still
   ringing from the impact; a longer run would see it settle);
4. the loop is in force: the master's motor never reaches its force limit in the window (within
   1 %). A loop that has run away statically (a cancellation filter that over-predicts the master's
   static compliance, :func:`sysid.teleoperation.internal_loop.lambda_max_from_response` at DC) ends pressed and quiet,
   held by a saturated motor: (1)-(3) alone would call it stable.

So an envelope that neither grows nor decays by 0.25 /s is a *bounded* oscillation (a limit
cycle, or the noise-driven ripple of a stable loop): stable when it is below 3 um, a limit cycle
(not stable contact: the hand feels it) above; that is what "stable" means in a sweep's largest
stable gain. 0.25 /s is the growth of a loop a few per cent above its limit (measured on the
bundled testbed with 10 ms each way: 2.3 % above the damping compensator's limit it grows at
0.21 /s, 1 % above the standard's at 0.05 /s; on the noise-free two-sided wall 2 % above the
standard's 5.56 at 0.33 /s), and over 16 periods of a 4.9 Hz crossing it changes the envelope by a
factor of 2.3. The fitted rate of a bounded limit cycle scatters over runs by 0.24 /s over 8
periods of that crossing (passivity and cancellation+passivity, lambda 3-60, four strikes: their
amplitude wanders), by 0.13 /s over 12 and by 0.1 /s over 16, where none of those 464 runs met the
growth clause. The verdicts are those of the run's physics, not of its length: a longer run refines
the fitted rates but calls the same loops growing, bounded or decaying
(``tests/teleoperation/search_independence.py``).

An unstable contact loop grows until the motor saturates and the slave bounces (millimetres), so
clearly unstable runs fail (1) by two orders of magnitude; a clearly stable one decays to the
noise floor (well below 1 um).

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

import math
from dataclasses import dataclass

import numpy as np

from sysid.errors import ParameterError
from sysid.trace import Trace

__all__ = ["CRITERION_SPAN_S", "CRITERION_TEXT", "CROSSING_FLOOR_HZ", "DEFAULT_CROSSING_HZ", "GAP_TOL_M",
           "GROWTH_FLOOR_M", "GROWTH_RATE_TOL_PER_S", "GROWTH_T", "OSC_BAND_HZ", "OSC_TOL_M", "OSC_WINDOW_S",
           "SATURATION_SHARE", "SETTLE_S", "WINDOW_PERIODS", "ContactVerdict", "Failure", "contact_stable",
           "criterion_span_s", "criterion_text", "dominant_frequency_hz", "failure_of", "growth_floor_m"]

SETTLE_S = 0.5


GAP_TOL_M = 20e-6


OSC_TOL_M = 3e-6


OSC_BAND_HZ = 20.0  # the band's lowest cutoff [Hz]; half the slowest crossing when that is below 40 Hz


OSC_WINDOW_S = 0.25  # the shortest span the final rms is taken over [s]


GROWTH_FLOOR_M = 0.2e-6  # sensor-noise jitter: the floor of a loop that reads unquantised positions


GROWTH_RATE_TOL_PER_S = 0.25  # an envelope changing by less than this is bounded [1/s]


GROWTH_T = 3.0  # a growth rate must exceed this many of its standard errors


WINDOW_PERIODS = 16  # the window holds at least this many periods of the slowest crossing


AMPLITUDE_PERIODS = 4  # the final rms is taken over at least this many periods


DEFAULT_CROSSING_HZ = 2 * OSC_BAND_HZ  # without a prediction: the loop without communication delay


CROSSING_FLOOR_HZ = 1.0  # below it the hand's voluntary motion lives: no slower crossing is resolved


SATURATION_SHARE = 0.99  # |Ff| at or above this share of the force limit counts as saturated


CRITERION_SPAN_S = SETTLE_S + 2 * OSC_WINDOW_S  # the least a run needs after the hold starts


@dataclass(frozen=True)
class ContactVerdict:
    """Per run of a batch: the criterion's measures and the verdict (arrays of one value per run)."""

    stable: np.ndarray  # bool
    max_gap_m: np.ndarray  # largest separation from the wall in the window
    oscillation_rms_m: np.ndarray  # the band's rms over the window's last max(0.25 s, 4 periods)
    growth_rate_per_s: np.ndarray  # slope of the log envelope over the window [1/s]
    motion: np.ndarray  # str: "growing", "bounded" or "decaying" (the envelope over the window)
    saturated_share: np.ndarray  # share of the window's ticks with the master motor at its limit
    window_s: tuple
    crossing_hz: float  # the slowest crossing the window and the band were set for
    band_hz: float  # the band's high-pass cutoff
    criterion: str = ""
    gap_tol_m: float = GAP_TOL_M  # the contact clause's tolerance the verdict was computed with
    osc_tol_m: float = OSC_TOL_M


def _crossing(crossing_hz: float | None) -> float:
    if crossing_hz is None:
        return DEFAULT_CROSSING_HZ
    if not (math.isfinite(crossing_hz) and crossing_hz > 0):
        raise ParameterError(f"{crossing_hz=} must be a positive frequency [Hz]")
    return max(float(crossing_hz), CROSSING_FLOOR_HZ)


def growth_floor_m(*encoder_steps_m: float) -> float:
    """The oscillation below which the criterion does not judge growth [m]: sensor-noise jitter
    (``GROWTH_FLOOR_M``), or one count of the coarsest encoder the loop reads, whichever is larger.
    Below one count a quantised loop forms and loses limit cycles of its own (on the bundled testbed,
    1 um encoders: the cancellation+passivity loop at lambda 25-28 rings up from 0.04 to 0.5 um at a
    moment set by the noise and stays there), which are bounded but grow while they form."""
    return max(GROWTH_FLOOR_M, *encoder_steps_m)


def criterion_span_s(crossing_hz: float | None = None) -> float:
    """What a run needs after its hold starts for the criterion with this slowest crossing [s]:
    the settling time and the window, ``WINDOW_PERIODS`` periods of it (at least 0.5 s)."""
    return SETTLE_S + max(2 * OSC_WINDOW_S, WINDOW_PERIODS / _crossing(crossing_hz))


def _band_hz(f_c: float) -> float:
    return min(OSC_BAND_HZ, f_c / 2)


def criterion_text(crossing_hz: float | None = None, floor_m: float = GROWTH_FLOOR_M) -> str:
    """The stability criterion in words, for the band and window this slowest crossing sets and this
    growth floor."""
    f_c = _crossing(crossing_hz)
    amp_s = max(OSC_WINDOW_S, AMPLITUDE_PERIODS / f_c)
    return (
        f"stable if, from {SETTLE_S} s after the hand's path stops to the end of the run (a window of at least "
        f"{WINDOW_PERIODS} periods of the slowest crossing the linear loop predicts, {f_c:.3g} Hz), the slave never "
        f"separates from the wall by more than {GAP_TOL_M * 1e6:.0f} um (contact kept); its oscillation above "
        f"{_band_hz(f_c):.3g} Hz is not growing (the envelope, its rms per period of {f_c:.3g} Hz, grows by at most "
        f"{GROWTH_RATE_TOL_PER_S:g} /s over the window, or within {GROWTH_T:g} standard errors, or by less over "
        f"either half, or stays below {floor_m * 1e6:.1f} um); it has decayed (rms below {OSC_TOL_M * 1e6:.0f} um "
        f"over the last "
        f"{amp_s:.3g} s) or is decaying (the envelope falls by more than {GROWTH_RATE_TOL_PER_S:g} /s over the "
        f"window and its second half): an oscillation that neither grows nor decays is a limit cycle, stable "
        f"contact only below {OSC_TOL_M * 1e6:.0f} um; and the master's motor never reaches {SATURATION_SHARE:.0%} "
        f"of its force limit in that window (the loop is in force, not held by saturation)"
    )


CRITERION_TEXT = criterion_text()


def _slopes(log_env: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares slope of each row of ``log_env`` against ``t`` (rows: runs), and its standard
    error from the residuals."""
    tc = t - t.mean()
    centred = log_env - log_env.mean(axis=1, keepdims=True)
    slope = centred @ tc / (tc @ tc)
    resid = centred - slope[:, None] * tc
    se = np.sqrt(np.sum(resid**2, axis=1) / max(t.size - 2, 1) / (tc @ tc))
    # Neighbouring periods' residuals are correlated when the envelope wanders: widen the error by
    # the AR(1) factor of their lag-one correlation.
    rho = np.clip(np.sum(resid[:, 1:] * resid[:, :-1], axis=1) / np.maximum(np.sum(resid**2, axis=1), 1e-300),
                  0.0, 0.95)
    return slope, se * np.sqrt((1 + rho) / (1 - rho))


def _envelope_rates(hp: np.ndarray, period: float) -> tuple[np.ndarray, ...]:
    """(rate over the window, its standard error, rate over the first half, over the second half)
    [1/s] of the log of the rms of each run over successive periods of ``period`` ticks (not
    necessarily whole: a period's ticks are those from round(i P) on, so that the blocks keep in
    step with the oscillation), counted back from the window's end."""
    nb = int(hp.shape[1] // period)
    edges = hp.shape[1] - np.round(period * np.arange(nb, -1, -1)).astype(int)
    power = np.add.reduceat(hp[:, edges[0]:] ** 2, edges[:-1] - edges[0], axis=1) / np.diff(edges)
    log_env = 0.5 * np.log(power + 1e-36)
    t = 0.5 * (edges[:-1] + edges[1:])
    h = nb // 2
    rate, se = _slopes(log_env, t)
    return rate, se, _slopes(log_env[:, :h], t[:h])[0], _slopes(log_env[:, h:], t[h:])[0]


def contact_stable(trace: Trace, *, settle_s: float = SETTLE_S, gap_tol_m: float = GAP_TOL_M,
                   osc_tol_m: float = OSC_TOL_M, crossing_hz: float | None = None,
                   floor_m: float = GROWTH_FLOOR_M) -> ContactVerdict:
    """Apply the stability criterion of the module docstring to each run of a contact trace.

    ``crossing_hz`` is the slowest frequency the loop can grow at (the linear loop's slowest
    predicted crossing); the run must last :func:`criterion_span_s` of it after the hold starts.
    ``floor_m`` is the oscillation below which growth is not judged (:func:`growth_floor_m` of the
    testbed's encoders).
    """
    from scipy.signal import butter, sosfilt, sosfilt_zi

    if "feedback_force_n" not in trace.signals or "slave_position_m" not in trace.signals:
        raise ParameterError("the criterion needs slave_position_m and feedback_force_n recorded")
    if not np.isfinite(trace.hold_start_s):
        raise ParameterError(f"the trace's hold_start_s = {trace.hold_start_s} does not say when the hand's path "
                             "stops; the criterion's window starts from it")
    f_c = _crossing(crossing_hz)
    fs = trace.rate_hz
    xs = trace["slave_position_m"]
    n = xs.shape[1]
    span = criterion_span_s(f_c) - SETTLE_S + settle_s
    if trace.hold_start_s + span > n / fs + 1e-9:
        raise ParameterError(f"the run ({n / fs:.2f} s) is too short for the criterion: it needs {span:.2f} s after "
                             f"the hold starts at {trace.hold_start_s:.2f} s ({WINDOW_PERIODS} periods of the slowest "
                             f"crossing, {f_c:.3g} Hz, after {settle_s} s of settling)")
    ih, i0 = int(np.ceil(trace.hold_start_s * fs)), int(np.ceil((trace.hold_start_s + settle_s) * fs))
    x = xs[:, ih:]
    ok_num = np.all(np.isfinite(x), axis=1)
    x = np.where(np.isfinite(x), x, 0.0)
    max_gap = np.max(trace.wall_m - x[:, i0 - ih:], axis=1)
    band = _band_hz(f_c)
    # Causal (a zero-phase filter's end transient would fall in the window), from the hold on, started
    # in its steady state for the first sample: its start transient is the ringing's, in the settling.
    sos = butter(4, band, btype="highpass", fs=fs, output="sos")
    hp = sosfilt(sos, x, axis=1, zi=sosfilt_zi(sos)[:, None, :] * x[None, :, :1])[0][:, i0 - ih:]
    n_amp = int(round(max(OSC_WINDOW_S, AMPLITUDE_PERIODS / f_c) * fs))
    osc = np.sqrt(np.mean(hp[:, -n_amp:] ** 2, axis=1))
    rate, rate_se, first, second = (r * fs for r in _envelope_rates(hp, max(fs / f_c, 1.0)))
    tol = GROWTH_RATE_TOL_PER_S
    growing = ((rate > tol) & (rate > GROWTH_T * rate_se) & (first > tol) & (second > tol) & (osc > floor_m))
    decaying = (rate < -GROWTH_RATE_TOL_PER_S) & (second < 0)
    ff = np.abs(trace["feedback_force_n"][:, i0:])
    sat_share = np.mean(~(ff < SATURATION_SHARE * trace.force_limit_n), axis=1)  # NaN counts as saturated
    stable = (ok_num & (max_gap <= gap_tol_m) & ~growing & ((osc <= osc_tol_m) | decaying) & ~trace.fault
              & (sat_share == 0))
    motion = np.where(growing, "growing", np.where(decaying, "decaying", "bounded"))
    return ContactVerdict(stable=stable, max_gap_m=np.where(ok_num, max_gap, np.inf),
                          oscillation_rms_m=np.where(ok_num, osc, np.inf),
                          growth_rate_per_s=np.where(ok_num, rate, np.nan), motion=motion,
                          saturated_share=sat_share, window_s=(i0 / fs, n / fs), crossing_hz=f_c, band_hz=band,
                          criterion=criterion_text(f_c, floor_m), gap_tol_m=gap_tol_m, osc_tol_m=osc_tol_m)


@dataclass(frozen=True)
class Failure:
    """How an unstable run of a compensator's sweep failed (see :func:`failure_of`)."""

    lam: float  # the unstable gain
    mode: str  # "contact lost", "oscillating", "limit cycle", "motor saturated" or "safe state"
    frequency_hz: float  # dominant frequency of the slave's motion in the criterion's window
    max_gap_m: float
    oscillation_rms_m: float
    saturated_share: float
    growth_rate_per_s: float = float("nan")  # the envelope's over the window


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
    motor saturated with the contact kept (a static runaway), an oscillation that grows
    ("oscillating"), else one that neither grows nor decays above the tolerance ("limit cycle").
    The dominant frequency of the slave's motion over the criterion's window says which loop is to
    blame: near the Nyquist crossing of :func:`sysid.teleoperation.internal_loop.lambda_max` for the
    linear instability, at the hand's few hertz for the bouncing the linear loop does not model.
    """
    fs = trace.rate_hz
    i0 = int(np.ceil(verdict.window_s[0] * fs - 1e-9))
    gap, osc = float(verdict.max_gap_m[i]), float(verdict.oscillation_rms_m[i])
    sat = float(verdict.saturated_share[i])
    if trace.fault[i]:
        mode = "safe state"
    elif not gap <= verdict.gap_tol_m:
        mode = "contact lost"
    elif sat > 0:
        mode = "motor saturated"
    elif verdict.motion[i] == "growing":
        mode = "oscillating"
    else:
        mode = "limit cycle"
    f = dominant_frequency_hz(trace["slave_position_m"][i, i0:], fs)
    return Failure(float(trace.lam[i]), mode, f, gap, osc, sat, float(verdict.growth_rate_per_s[i]))
