"""Right models are called good: simulated single-mode and two-mass devices (random rigs of
:func:`sysid.simulated_rig.random_rig`: latency, drive poles, position, velocity and acceleration
sensors, sweeps, random binary and multisines, output noise of 0.3-5 %, and a quantised output: a
step of 1e-3 of the noise-free output's spread), fitted as ``teleid fit`` fits them.
"""

from dataclasses import replace

import numpy as np
import pytest

from sysid.identification.etfe import etfe, thin_response
from sysid.identification.identify import identify
from sysid.simulated_rig import random_rig, simulate_rig

pytestmark = pytest.mark.slow  # 40 rigs simulated and fitted

SEEDS = range(20)


def _identified(seed: int, plant: str):
    case = random_rig(seed, plant=plant)
    clean = simulate_rig(replace(case.rig, noise_rms=0.0), case.command_n, case.fs_hz)
    rig = replace(case.rig, resolution=1e-3 * float(np.std(clean)))
    y = simulate_rig(rig, case.command_n, case.fs_hz, rng=np.random.default_rng(seed + 55))
    fr = thin_response(etfe(case.command_n, y, case.fs_hz, output_kind=rig.output_kind, estimator="auto"))
    return case, identify(fr)


@pytest.fixture(scope="module")
def single():
    return [_identified(seed, "single") for seed in SEEDS]


@pytest.fixture(scope="module")
def two_mass():
    return [_identified(seed, "two-mass") for seed in SEEDS]


def _report(cases):
    for case, result in cases:
        red = result.reduced
        print(case.seed, case.excitation, case.rig.output_kind, f"{case.truth.resonance_hz:.1f} Hz", red.structure,
              red.verdict, f"{red.model.resonance_hz / case.truth.resonance_hz - 1:+.2e}", result.full.verdict)


def test_single_mode_devices_are_good_and_right(single):
    # Measured on these 20: every reduced model good, resonance within 5e-5 of the truth.
    _report(single)
    bad = [(c.seed, r.reduced.verdict, r.reduced.quality.reason) for c, r in single if r.reduced.verdict != "good"]
    assert not bad, bad
    errors = [abs(r.reduced.model.resonance_hz / c.truth.resonance_hz - 1) for c, r in single]
    assert max(errors) <= 1e-3, errors


def test_a_full_model_within_one_percent_of_the_truth_is_good(two_mass):
    # Measured: 5 of the 20 full models reach 1 % on both modes (0.0016-0.4 %); all 5 are good.
    _report(two_mass)
    close = [(c, r) for c, r in two_mass if r.full.model is not None and len(r.full.resonances_hz) == 2
             and np.max(np.abs(np.array(r.full.resonances_hz) / np.array(c.rig.plant.resonances_hz()) - 1)) <= 0.01]
    assert len(close) >= 4
    assert all(r.full.verdict == "good" for _, r in close), [(c.seed, r.full.quality.reason) for c, r in close]


def test_right_models_are_good_on_95_percent_of_the_rigs(single, two_mass):
    # Measured: 40 of 40 good, the reduced mode within 3.4 % of the two-mass devices' structural mode
    # (median 0.2 %) and within 5e-5 of the single modes.
    good = sum(r.reduced.verdict == "good" for _, r in [*single, *two_mass])
    assert good >= 38, good
    errors = [abs(r.reduced.model.resonance_hz / c.truth.resonance_hz - 1)
              for c, r in two_mass if r.reduced.verdict == "good"]
    assert max(errors) <= 0.05, errors
