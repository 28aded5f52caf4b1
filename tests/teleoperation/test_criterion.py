"""The stability criterion on synthetic contact records whose envelope is known: its growth rate, and
what it calls growing, bounded and decaying (sysid.teleoperation.criterion)."""

import numpy as np
import pytest

from sysid.errors import ParameterError
from sysid.teleoperation.criterion import (
    GROWTH_RATE_TOL_PER_S,
    OSC_TOL_M,
    WINDOW_PERIODS,
    contact_stable,
    criterion_span_s,
    failure_of,
)
from sysid.trace import Trace

FS = 5000.0
HOLD_S = 0.75
WALL_M = 0.01
PRESS_M = 30e-6  # the slave's static penetration while the hand presses


def contact_trace(oscillations, duration_s, *, gap_m=None):
    """A batch of pressed contacts: slave position = wall + the press + each row of ``oscillations``
    (a function of t, one per run), in contact throughout (or off the wall by ``gap_m``), the motor
    far from its limit."""
    t = np.arange(int(round(duration_s * FS))) / FS
    xs = np.array([WALL_M + PRESS_M + f(t) for f in oscillations])
    if gap_m is not None:
        xs[:, -1] = WALL_M - gap_m
    n = len(oscillations)
    return Trace(time_s=t, signals={"slave_position_m": xs, "feedback_force_n": np.full_like(xs, 2.0)},
                 lam=np.arange(1.0, n + 1), names=("",) * n, fault=np.zeros(n, bool), fault_tick=np.full(n, -1),
                 saturated_ticks=np.zeros(n, int), dissipated_j=np.zeros(n), wall_m=WALL_M, hold_start_s=HOLD_S,
                 rate_hz=FS, force_limit_n=20.0)


def ringing(amplitude_m, rate_per_s, f_hz):
    """An oscillation at f_hz whose envelope is amplitude_m e^{rate t} (t from the hold)."""
    return lambda t: amplitude_m * np.exp(rate_per_s * (t - HOLD_S)) * np.sin(2 * np.pi * f_hz * t)


@pytest.mark.parametrize("f_hz", [4.0, 70.0])
def test_the_growth_rate_is_the_envelopes_exponent_and_says_growing_bounded_or_decaying(f_hz):
    """The rms over each whole period of A e^{rt} sin(2 pi f t) is A e^{rt} / sqrt(2) times a factor
    that depends on r/f alone, so the log-envelope's slope is r: a slow crossing (4 Hz, a delayed
    loop's) and the structural mode's (70 Hz) alike."""
    rates = [-1.5, -0.1, 0.0, 0.1, 0.6]
    duration = HOLD_S + criterion_span_s(f_hz)
    v = contact_stable(contact_trace([ringing(1e-6, r, f_hz) for r in rates], duration), crossing_hz=f_hz)
    # 0.005 /s (measured: 0.002 at 4 Hz, 0.0002 at 70 Hz): the high-pass's start transient, which
    # decays over a few periods of its f/2 cutoff from the hold, reaches a little into the window.
    np.testing.assert_allclose(v.growth_rate_per_s, rates, atol=0.005)
    assert list(v.motion) == ["decaying", "bounded", "bounded", "bounded", "growing"]
    assert v.crossing_hz == f_hz and v.band_hz == min(20.0, f_hz / 2)


def test_a_bounded_oscillation_is_stable_below_the_tolerance_and_a_limit_cycle_above_it():
    """Neither growing nor decaying by more than the tolerance: a ripple of 1 um rms is stable
    contact, one of 6 um a limit cycle (the hand feels it). A decaying ring still above the
    tolerance at the end of the run is stable (it settles), a growing one is not, and a slow wander
    of a limit cycle's amplitude (up and down by half, once a second) is not growth."""
    f = 5.0
    wander = lambda t: 2.8e-6 * (1 + 0.5 * np.sin(2 * np.pi * 1.0 * t)) * np.sin(2 * np.pi * f * t)  # noqa: E731
    runs = [ringing(np.sqrt(2) * 1e-6, 0.0, f), ringing(np.sqrt(2) * 6e-6, 0.0, f),
            ringing(25e-6, -0.4, f), ringing(1e-6, 1.0, f), wander]
    v = contact_stable(contact_trace(runs, HOLD_S + criterion_span_s(f)), crossing_hz=f)
    assert list(v.stable) == [True, False, True, False, True]
    assert v.oscillation_rms_m[2] > OSC_TOL_M and v.motion[2] == "decaying"
    assert v.motion[4] == "bounded" and abs(v.growth_rate_per_s[4]) < GROWTH_RATE_TOL_PER_S
    np.testing.assert_allclose(v.oscillation_rms_m[:2], [1e-6, 6e-6], rtol=0.01)  # whole periods of a sine
    tr = contact_trace(runs, HOLD_S + criterion_span_s(f))
    assert [failure_of(tr, v, i).mode for i in (1, 3)] == ["limit cycle", "oscillating"]


def test_contact_lost_fails_whatever_the_oscillation():
    f = 40.0
    tr = contact_trace([ringing(1e-7, -1.0, f)], HOLD_S + criterion_span_s(f), gap_m=50e-6)
    v = contact_stable(tr, crossing_hz=f)
    assert not v.stable[0] and failure_of(tr, v, 0).mode == "contact lost"


def test_the_window_must_hold_the_slowest_crossings_periods():
    """16 periods of a 4 Hz crossing are 4 s: a run that ends sooner is refused, not judged."""
    f = 4.0
    assert criterion_span_s(f) == pytest.approx(0.5 + WINDOW_PERIODS / f)
    short = contact_trace([ringing(1e-6, 0.0, f)], HOLD_S + criterion_span_s(f) - 0.1)
    with pytest.raises(ParameterError, match="too short for the criterion"):
        contact_stable(short, crossing_hz=f)
    assert criterion_span_s(200.0) == criterion_span_s() == 1.0  # never under 0.5 s of window
