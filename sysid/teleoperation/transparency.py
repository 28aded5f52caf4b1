"""What a stabiliser costs: how well the hand feels what the slave touches, and how the contact settles.

Two measurements of the runs of :func:`sysid.teleoperation.simulate.simulate`:

* :func:`transparency` -- free-space tracking and the high-frequency force the hand feels, at one
  common gain, on the noise-free testbed (the compensator's own price, not the sensors').
* :func:`contact_figures` -- at hard contact, each compensator at a gain of its own (a common one,
  or its largest stable gain): the force error the hand feels while it presses, the settling of the
  contact, the energy the passivity controller dissipated, and the stability verdict, on the
  testbed as simulated (noise and quantisation on, as the sweep that found the gain). A compensator
  that is stable because it does not let the force through says so here: its force error is near 1.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from sysid.errors import ParameterError
from sysid.teleoperation.compensators import Compensation
from sysid.teleoperation.criterion import OSC_WINDOW_S, ContactVerdict, contact_stable, growth_floor_m
from sysid.teleoperation.scenarios import DEFAULT_CONTACT, DEFAULT_TRACKING, ContactScenario, TrackingScenario
from sysid.teleoperation.simulate import DEFAULT_OPTIONS, SimulationOptions, simulate
from sysid.testbed import Testbed
from sysid.trace import Trace

__all__ = ["CONTACT_SIGNALS", "SETTLING_BAND", "ContactFigures", "Transparency", "contact_figures",
           "contact_figures_of", "transparency"]

# The contact has settled once its force stays within this share of its final value.
SETTLING_BAND = 0.05


# What a contact trace must record for the stability criterion and :func:`contact_figures_of`.
CONTACT_SIGNALS = ("slave_position_m", "feedback_force_n", "contact_force_n", "hand_force_n")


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
    tracking: TrackingScenario = DEFAULT_TRACKING,
    contact: ContactScenario = DEFAULT_CONTACT,
    band_hz: float = 20.0,
    progress: Callable[[int], object] | None = None,
) -> dict:
    """Free-space tracking and felt high-frequency force of each compensator at the gain ``lam``.

    Notes
    -----
    Runs on ``testbed.ideal()`` (no noise, no quantisation), so the figures measure the compensator,
    not the sensors, in one batch of the tracking and the contact runs (:func:`transparency_ticks`
    ticks of ``progress``).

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
    fs = testbed.loop.rate_hz
    nc = len(names)
    if int(round(tracking.duration_s * fs)) != int(round(contact.duration_s * fs)):
        raise ParameterError(f"the tracking ({tracking.duration_s} s) and contact ({contact.duration_s} s) runs "
                             "of one transparency batch must last as long")
    # One batch for both scenarios: a tick of the batch loop costs about the same for 5 runs as for
    # 10, so this halves the time. The runs are independent, element by element.
    both = simulate(testbed.ideal(), lam=np.full(2 * nc, lam), compensation=comps * 2,
                    scenario=[tracking] * nc + [contact] * nc,
                    record=("master_position_m", "slave_position_m", "contact_force_n", "hand_force_n",
                            "feedback_force_n"), options=SimulationOptions(mu=mu), progress=progress)
    tr = {k: v[:nc] for k, v in both.signals.items()}
    tc = {k: v[nc:] for k, v in both.signals.items()}
    rms_e, ratio, lag = _tracking(tr, tracking, fs, mu)
    share, shown = _hf_shares(tc, lam, fs, band_hz)
    return {nm: Transparency(float(rms_e[i]), float(ratio[i]), float(lag[i]), float(share[i]), float(shown[i]))
            for i, nm in enumerate(names)}


def _tracking(tr: dict, tracking: TrackingScenario, fs: float, mu: float):
    """(rms error, rms error / rms motion, lag) of the tracking runs (see :func:`transparency`)."""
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
    return rms_e, rms_e / rms_r, lag


def _hf_shares(tc: dict, lam: float, fs: float, band_hz: float):
    """(felt, displayed) high-frequency shares of the contact runs (see :func:`transparency`)."""
    Fc = tc["contact_force_n"]
    share = np.full(Fc.shape[0], np.nan)
    shown = np.full(Fc.shape[0], np.nan)
    for i in range(Fc.shape[0]):
        touch = np.nonzero(Fc[i] > 0)[0]
        if touch.size == 0:
            continue
        i0 = touch[0]
        i1 = min(i0 + int(0.3 * fs), Fc.shape[1])
        ref = lam * Fc[i, i0:i1]
        hf = np.fft.rfftfreq(i1 - i0, 1 / fs) > band_hz
        e_ref = _energy(ref, hf)
        if e_ref > 0:
            share[i] = _energy(tc["hand_force_n"][i, i0:i1], hf) / e_ref
            shown[i] = _energy(-tc["feedback_force_n"][i, i0:i1], hf) / e_ref
    return share, shown


def _energy(x: np.ndarray, band: np.ndarray) -> float:
    """Energy of the mean-free record ``x`` in the DFT bins where ``band`` is true."""
    return np.sum(np.abs(np.fft.rfft(x - x.mean()))[band] ** 2)


@dataclass(frozen=True)
class ContactFigures:
    """One compensator at hard contact at one gain (see :func:`contact_figures`)."""

    lam: float
    force_error_rms: float  # rms of (hand force + lam Fc) / rms of lam Fc while pressed (nan: no contact)
    settling_s: float  # from the hold to a contact force within its band of its final value (nan: never)
    dissipated_j: float  # the passivity controller's dissipation over the run (0 without one)
    stable: bool  # the contact criterion's verdict (sysid.teleoperation.criterion)


def contact_figures(
    testbed: Testbed,
    cases: Sequence[tuple[Compensation, float]],
    *,
    scenario: ContactScenario = DEFAULT_CONTACT,
    rng: np.random.Generator | None = None,
    options: SimulationOptions = DEFAULT_OPTIONS,
    progress: Callable[[int], object] | None = None,
    crossing_hz: float | None = None,
) -> list[ContactFigures]:
    """Each (compensation, gain) of ``cases`` at hard contact, in one batch on the testbed as given.

    Parameters
    ----------
    testbed : Testbed
        Simulated as it is (noise and quantisation on: ``rng`` is then required).
    cases : sequence of (Compensation, float)
    scenario : ContactScenario
        The strike; it must leave the stability criterion its window.
    rng : numpy Generator
    options : SimulationOptions
        The position scale and the wall's kind.
    progress : callable, optional
        Called with the number of ticks done (one batch).
    crossing_hz : float, optional
        The slowest crossing the stability criterion watches for
        (:func:`sysid.teleoperation.criterion.contact_stable`); the scenario must last long enough.

    Notes
    -----
    With Fc the contact force and the hand force ku (xh - xu) + bu (vh - vu) on the handle (what the
    user feels; :mod:`sysid.teleoperation.simulate`), over the hold (the hand's path has stopped
    beyond the wall: the user presses on it, from ``hold_start_s`` to the end of the run)

        force_error_rms = rms(hand force + lam Fc) / rms(lam Fc),

    0 for a display that gives the hand exactly -lam Fc, 1 for one that gives it nothing. The
    strike before the hold is measured by :func:`transparency`'s felt share and by the settling:
    the contact has settled at the first time after the hold starts from which Fc stays within a
    band about its final value (the mean over the run's last 0.25 s): :data:`SETTLING_BAND` of it,
    but not narrower than the force of one count of the slave's encoder (ke times its step: the
    servo cannot hold the contact finer than that). nan when it does not settle within the run or
    ends out of contact.
    """
    scenario.check(for_criterion=True)
    lam = np.array([g for _, g in cases], dtype=float)
    tr = simulate(testbed, lam=lam, compensation=[c for c, _ in cases], scenario=scenario, rng=rng,
                  record=CONTACT_SIGNALS, options=replace(options, names=None), progress=progress)
    floor = growth_floor_m(testbed.slave.encoder_resolution, testbed.master.encoder_resolution)
    return contact_figures_of(testbed, tr, contact_stable(tr, crossing_hz=crossing_hz, floor_m=floor))


def contact_figures_of(testbed: Testbed, trace: Trace, verdict: ContactVerdict) -> list[ContactFigures]:
    """:func:`contact_figures` of every run of a contact trace that recorded :data:`CONTACT_SIGNALS`
    (e.g. a sweep's), with the criterion's verdict on it."""
    count_n = testbed.environment.stiffness * testbed.slave.encoder_resolution
    return [ContactFigures(float(trace.lam[i]), *_press(trace, i, count_n), float(trace.dissipated_j[i]),
                           bool(verdict.stable[i])) for i in range(trace.lam.size)]


def _press(tr: Trace, i: int, count_n: float) -> tuple[float, float]:
    """(force_error_rms, settling_s) of run i (see :func:`contact_figures`)."""
    fs = tr.rate_hz
    i0 = int(np.ceil(tr.hold_start_s * fs))
    Fc, hand, lam = tr["contact_force_n"][i, i0:], tr["hand_force_n"][i, i0:], tr.lam[i]
    want = lam * Fc
    if not np.any(want > 0):
        return float("nan"), float("nan")
    error = float(np.sqrt(np.mean((hand + want) ** 2) / np.mean(want**2)))
    final = float(np.mean(Fc[-int(OSC_WINDOW_S * fs):]))
    outside = np.nonzero(np.abs(Fc - final) > max(SETTLING_BAND * final, count_n))[0]
    if final <= 0 or (outside.size and outside[-1] == Fc.size - 1):
        return error, float("nan")
    return error, float((outside[-1] + 1) / fs) if outside.size else 0.0
