"""The structure search: its one choice rule, and a sensor roll-off inside the band, declared or not.

The rigs are :func:`sysid.simulated_rig.random_rig`'s seeds 0-3 (position, acceleration, position and
velocity sensors, latencies 0-2.4 ms, binary and log-sweep protocols), each given a 2nd-order
Butterworth low-pass at three times its resonance: inside the band the reduced fit uses
(0.5-4 x the resonance), where its lag would otherwise be taken for delay.
"""

from dataclasses import replace

import numpy as np
import pytest

from sysid.identification.etfe import etfe, thin_response
from sysid.identification.identify import FitOptions, identify
from sysid.identification.sampled_models import cancellation_filter
from sysid.identification.structure_search import MIN_IMPROVEMENT, Scored, better
from sysid.models import MeasurementChain
from sysid.simulated_rig import random_rig, rig_truth

SEEDS = range(4)


def test_a_larger_structure_is_chosen_only_when_it_predicts_held_out_records_better():
    from sysid.identification.heldout import HeldOut

    def scored(chi2):
        return Scored(fit=None, heldout=HeldOut("leave-one-record-out", 3, chi2, 1.5, 0.0), eligible=True)

    small = scored(10.0)
    assert better(scored(10.0 * (1 - MIN_IMPROVEMENT)), small)
    assert not better(scored(10.0 * (1 - MIN_IMPROVEMENT) + 1e-9), small)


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
    # carries it, and the summary warns), the mode stays within 3 % and the model good.
    failures = []
    for case, fr in rolled_off:
        red = identify(fr, FitOptions(model="reduced")).reduced
        lo, hi = red.band_hz
        chain = red.chain
        inside = (chain.lowpass_hz is not None and chain.lowpass_hz < hi) or (
            chain.highpass_hz is not None and chain.highpass_hz > lo)
        error = red.model.resonance_hz / case.truth.resonance_hz - 1
        print(case.seed, red.structure, f"{error:+.2e}", red.verdict, red.heldout.attenuation_median)
        if inside or abs(error) > 0.03 or red.verdict != "good":
            failures.append((case.seed, red.structure, error, red.verdict))
    assert not failures, failures


@pytest.mark.slow
def test_a_declared_roll_off_is_recovered_and_left_out_of_the_filter(rolled_off):
    # Declared with the sensor, the roll-off is held at its value (not fitted), the mode within 3 %,
    # the delay within 0.1 ms of the latency, and the exported filter is the same with or without it.
    failures = []
    for case, fr in rolled_off:
        sensor = MeasurementChain(lowpass_hz=case.rig.lowpass_hz, lowpass_order=2)
        red = identify(fr, FitOptions(model="reduced", sensor=sensor)).reduced
        error = red.model.resonance_hz / case.truth.resonance_hz - 1
        delay_error = red.chain.delay_s - case.truth.latency_s
        if not (red.chain.lowpass_hz == case.rig.lowpass_hz and "lowpass" not in red.structure
                and abs(error) <= 0.03 and abs(delay_error) <= 1e-4 and red.verdict == "good"):
            failures.append((case.seed, red.structure, error, delay_error, red.verdict))
        filt = cancellation_filter(red.model, case.fs_hz, chain=red.chain, method=red.filter_method)
        same = cancellation_filter(red.model, case.fs_hz, chain=red.chain.drive(), method=red.filter_method)
        assert np.array_equal(filt.b, same.b) and np.array_equal(filt.a, same.a)
    assert not failures, failures


def test_a_sensor_low_pass_is_tried_only_beside_its_device_twin():
    # A first-order low-pass has a drive pole's response, a Butterworth pair a roll-off's at 0.707:
    # the first such lag is the device's (the filter carries it), a sensor low-pass only a second.
    from sysid.identification.chain_fit import Structure
    from sysid.identification.structure_search import LOWPASS

    assert LOWPASS.structures(Structure(delay=True)) == []
    assert LOWPASS.structures(Structure(delay=True, pole=True)) == [Structure(delay=True, pole=True, lowpass=1)]
    assert LOWPASS.structures(Structure(delay=True, rolloff=True)) == [Structure(delay=True, rolloff=True, lowpass=2)]


def test_a_drive_pole_above_the_band_is_exported_as_the_devices():
    # One mode at 80 Hz behind a 700 Hz drive pole and 0.6 ms, velocity sensor, three trials of a log
    # sweep at 10 kHz: the pole lies above the fit band, where a sensor's low-pass would also be
    # allowed, and has exactly its response. The exported filter must carry it.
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
    assert red.chain.lowpass_hz is None, red.structure
    assert red.chain.drive_pole_hz == pytest.approx(700.0, rel=0.05), red.structure
