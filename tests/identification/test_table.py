"""The table of structures: which rows apply, the one choice rule, and a sensor roll-off inside the
band, declared or not.

The rigs of the roll-off tests are :func:`sysid.simulated_rig.random_rig`'s seeds 0-3 (position,
acceleration, position and velocity sensors, latencies 0-2.4 ms, binary and log-sweep protocols),
each given a 2nd-order Butterworth low-pass at three times its resonance: inside the band the reduced
fit uses (0.5-4 x the resonance), where its lag would otherwise be taken for delay.
"""

from dataclasses import replace

import numpy as np
import pytest

from sysid.chain import Antiresonance, Chain, Delay, DrivePole, DriveRolloff, SensorHighpass, SensorLowpass
from sysid.identification.etfe import etfe, thin_response
from sysid.identification.fit import Context, Structure
from sysid.identification.heldout import HeldOut
from sysid.identification.identify import FitOptions, identify
from sysid.identification.table import MIN_IMPROVEMENT, Scored, choose, rows
from sysid.simulated_rig import random_rig, rig_truth
from tests.conftest import known_sensor

SEEDS = range(4)


class _Fit:
    def __init__(self, structure):
        self.structure = structure


def _scored(structure: Structure, chi2: float, ceiling: float = 0.3, eligible: bool = True) -> Scored:
    return Scored(_Fit(structure), HeldOut("leave-one-record-out", 4, chi2, ceiling, 0.0), eligible)  # type: ignore


SMALL = Structure.of("reduced", Delay)
LARGER = Structure.of("reduced", Delay, DrivePole)
LARGEST = Structure.of("reduced", Delay, DrivePole, DriveRolloff)


def test_the_simplest_row_within_the_noise_of_the_best_is_chosen():
    best = 10.0
    edge = best / (1 - MIN_IMPROVEMENT)
    assert choose([_scored(SMALL, edge), _scored(LARGER, best)]).structure == SMALL
    assert choose([_scored(SMALL, edge * (1 + 1e-9)), _scored(LARGER, best)]).structure == LARGER
    # at the noise floor every row is as good as the best can be: the simplest there wins
    floor = 0.3 * 3 / 4
    assert choose([_scored(SMALL, floor * 1.04), _scored(LARGER, floor * 0.5), _scored(LARGEST, floor * 0.4)]
                  ).structure == SMALL
    # an excluded row (--no-delay's delayed rows) is never chosen, however good
    assert choose([_scored(SMALL, 50.0), _scored(LARGER, 1.0, eligible=False)]).structure == SMALL
    # among rows of as many parameters the better prediction
    two = Structure.of("reduced", Delay, (SensorHighpass, 2))
    assert choose([_scored(LARGER, 5.0), _scored(two, 4.0)]).structure == two


def _labels(context, **options):
    return {s.label() for s in rows("reduced", context, **options)}


def test_the_rows_that_apply():
    position, velocity = Context(5000.0, 0), Context(5000.0, 1)
    # a position sensor has no AC coupling; velocity and acceleration sensors may, of order 1 or 2
    assert not any("highpass" in label for label in _labels(position, delay=None))
    assert {"reduced+delay+highpass1", "reduced+delay+highpass2"} <= _labels(velocity, delay=None)
    # never a sensor low-pass: it has a drive pole's or a roll-off's response
    assert not any("lowpass" in label for label in _labels(velocity, delay=None, antiresonance=True))
    # the delay: free (every row but the bare one), imposed, declared, excluded
    free = _labels(position, delay=None)
    assert "reduced" in free and all(label == "reduced" or "delay" in label for label in free)
    assert "reduced" not in _labels(position, delay=True)
    declared = Context(5000.0, 0, fixed=Chain((Delay(1e-3, declared=True),)), delay_known=True)
    assert not any("delay" in label for label in _labels(declared, delay=None))
    excluded = _labels(position, delay=False)
    assert {"reduced+pole", "reduced+delay+pole"} <= excluded
    # a declared sensor factor is held, not fitted
    declared_hp = Context(5000.0, 2, fixed=Chain((SensorHighpass(20.0, 2, declared=True),)))
    assert not any("highpass" in label for label in _labels(declared_hp, delay=None))
    # the antiresonance where the data may hold two masses
    assert not any("antiresonance" in label for label in _labels(position, delay=None))
    assert "reduced+antiresonance+delay" in _labels(position, delay=None, antiresonance=True)
    assert len(rows("reduced", velocity, delay=None, antiresonance=True)) == 1 + 2 * 4 * 3


def test_the_choice_is_predicted_by_the_printed_table():
    # the fit's table as MODEL.json keeps it and `teleid fit --explain` prints it: the chosen row is
    # what the rule gives on those scores alone
    case = random_rig(3)  # a velocity sensor, a drive pole, a log sweep
    fr = thin_response(etfe(case.command_n, case.run(), case.fs_hz, output_kind=case.rig.output_kind,
                            estimator="auto"))
    red = identify(fr, FitOptions(model="reduced")).reduced
    table = red.fitted.explain
    assert table and sum(row["chosen"] for row in table) == 1
    eligible = [row for row in table if row["eligible"]]
    best = min(row["heldout_chi2"] for row in eligible)
    near = [row for row in eligible
            if row["heldout_chi2"] <= max(best, row["noise_floor"]) / (1 - MIN_IMPROVEMENT)]
    predicted = min(near, key=lambda row: (row["parameters"], row["heldout_chi2"]))
    assert predicted["chosen"] and predicted["structure"] == red.structure
    assert red.fitted.tried == {row["structure"]: row["heldout_chi2"] for row in table}


@pytest.fixture(scope="module")
def rolled_off():
    """(case, fr) for each seed, its sensor rolled off at three times the resonance."""
    out = []
    for seed in SEEDS:
        case = random_rig(seed)
        rig = replace(case.rig, lowpass_hz=3 * case.truth.resonance_hz, lowpass_order=2)
        case = replace(case, rig=rig, truth=rig_truth(rig))
        out.append((case, thin_response(etfe(case.command_n, case.run(), case.fs_hz, output_kind=rig.output_kind,
                                             estimator="auto"))))
    return out


@pytest.mark.slow
def test_an_undeclared_roll_off_inside_the_band_is_the_devices_not_a_sensor_filter(rolled_off):
    # No fitted sensor corner lies inside the band; the roll-off is taken as the device's (the filter
    # carries it, and the summary warns), the mode stays within 3 %.
    failures = []
    for case, fr in rolled_off:
        # the rig's own high-pass declared, the roll-off not (issue 24: so the verdict takes the worse
        # reading of whether the fitted roll-off is the sensor's)
        sensor, settled = known_sensor(replace(case.rig, lowpass_hz=None))
        red = identify(fr, FitOptions(model="reduced", sensor=sensor, settled=settled - {"lowpass_hz"})).reduced
        lo, hi = red.band_hz
        hp = red.chain.get(SensorHighpass)
        inside = red.chain.get(SensorLowpass) is not None or (hp is not None and hp.hz > lo)
        error = red.model.resonance_hz / case.truth.resonance_hz - 1
        print(case.seed, red.structure, f"{error:+.2e}", red.verdict, red.heldout.attenuation)
        # good, or poor under the worse reading of the split (issue 24: the fitted roll-off may be the
        # sensor's, which the filter would leave out), which the reason names (measured: 3 of 20)
        split = red.verdict != "good" and "worse reading" in red.quality.reason
        if inside or abs(error) > 0.03 or not (red.verdict == "good" or split):
            failures.append((case.seed, red.structure, error, red.verdict))
    assert not failures, failures


@pytest.mark.slow
def test_a_declared_roll_off_is_recovered_and_left_out_of_the_filter(rolled_off):
    # Declared with the sensor, the roll-off is held at its value (not fitted), the mode within 3 %,
    # the delay within 0.1 ms of the latency, and the exported filter is the same with or without it.
    failures = []
    for case, fr in rolled_off:
        sensor, settled = known_sensor(case.rig)  # the roll-off and the rig's high-pass, if any
        red = identify(fr, FitOptions(model="reduced", sensor=sensor, settled=settled)).reduced
        error = red.model.resonance_hz / case.truth.resonance_hz - 1
        delay_error = red.chain.delay_s - case.truth.latency_s
        lp = red.chain.get(SensorLowpass)
        if not (lp is not None and lp.hz == case.rig.lowpass_hz and lp.declared and "lowpass" not in red.structure
                and abs(error) <= 0.03 and abs(delay_error) <= 1e-4 and red.verdict == "good"):
            failures.append((case.seed, red.structure, error, delay_error, red.verdict))
        filt = red.chain.filter(red.model, case.fs_hz, method=red.filter_method)
        same = red.chain.device().filter(red.model, case.fs_hz, method=red.filter_method)
        assert np.array_equal(filt.b, same.b) and np.array_equal(filt.a, same.a)
    assert not failures, failures


def test_a_drive_pole_above_the_band_is_exported_as_the_devices():
    # One mode at 80 Hz behind a 700 Hz drive pole and 0.6 ms, velocity sensor, three trials of a log
    # sweep at 10 kHz: the pole lies above the fit band, where a sensor's low-pass would have exactly
    # its response. The exported filter must carry it.
    from scipy.signal import chirp

    from sysid.models import ReducedModel
    from sysid.simulated_rig import Rig, simulate_rig

    fs, m, f0 = 10000.0, 0.1, 80.0
    k = m * (2 * np.pi * f0) ** 2
    rig = Rig(plant=ReducedModel(mass=m, damping=2 * 0.05 * np.sqrt(k * m), stiffness=k), drive_pole_hz=700.0,
              latency_s=6e-4, output_kind="velocity", noise_rms=2e-5)
    t = np.arange(int(2.0 * fs)) / fs
    command = np.tile(chirp(t, 5.0, t[-1], 1000.0, method="logarithmic"), (3, 1))
    y = simulate_rig(rig, command, fs, rng=np.random.default_rng(3))
    red = identify(thin_response(etfe(command, y, fs, output_kind="velocity"))).reduced
    assert red.verdict == "good", red.quality.reason
    assert red.band_hz[1] < 700.0
    pole = red.chain.get(DrivePole)
    assert pole is not None and pole.hz == pytest.approx(700.0, rel=0.05), red.structure
    assert pole in red.chain.filter(red.model, fs, method=red.filter_method).chain.factors
    assert Antiresonance not in {type(f) for f in red.chain.factors}
