"""Right models are called good: simulated single-mode and two-mass devices (random rigs of
:func:`sysid.simulated_rig.random_rig`: latency, drive poles, position, velocity and acceleration
sensors, sweeps, random binary and multisines, output noise of 0.3-5 %, and a quantised output: a
step of 1e-3 of the noise-free output's spread), fitted as ``teleid fit`` fits them.
"""

from dataclasses import replace

import numpy as np
import pytest

from sysid.identification.etfe import etfe, thin_response
from sysid.identification.identify import FitOptions, identify
from sysid.simulated_rig import random_rig, simulate_rig
from tests.conftest import known_sensor

pytestmark = pytest.mark.slow  # 68 rigs simulated and fitted

SEEDS = range(20)


TWO_MASS_SEEDS = range(48)


def _identified(seed: int, plant: str):
    case = random_rig(seed, plant=plant)
    clean = simulate_rig(replace(case.rig, noise_rms=0.0), case.command_n, case.fs_hz)
    rig = replace(case.rig, resolution=1e-3 * float(np.std(clean)))
    y = simulate_rig(rig, case.command_n, case.fs_hz, rng=np.random.default_rng(seed + 55))
    fr = thin_response(etfe(case.command_n, y, case.fs_hz, output_kind=rig.output_kind, estimator="auto"))
    # the sensor declared as a user who knows it declares it (issue 24: undeclared, the verdict takes
    # the worse reading of which factors are the sensor's)
    sensor, settled = known_sensor(rig)
    return case, identify(fr, FitOptions(sensor=sensor, settled=settled))


@pytest.fixture(scope="module")
def single():
    return [_identified(seed, "single") for seed in SEEDS]


@pytest.fixture(scope="module")
def two_mass():
    return [_identified(seed, "two-mass") for seed in TWO_MASS_SEEDS]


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
    # A full model within 1 % of both modes is good where the data resolve its hand's mode; where
    # they do not (a right answer from one bin of its half-power band), it is poor and says which
    # bins it would need: nothing in the data could have told it right from the wrong ones.
    _report(two_mass)
    close = [(c, r) for c, r in two_mass if r.full.model is not None and len(r.full.resonances_hz) == 2
             and np.max(np.abs(np.array(r.full.resonances_hz) / np.array(c.rig.plant.resonances_hz()) - 1)) <= 0.01]
    resolved = [(c, r) for c, r in close if all(_resolved(c, r, m) for m in c.rig.plant.modes())]
    assert len(resolved) >= 4
    assert all(r.full.verdict == "good" for _, r in resolved), [(c.seed, r.full.quality.reason) for c, r in resolved]
    assert all("would need" in r.full.quality.reason for _, r in close if r.full.verdict != "good")


def test_right_models_are_good_on_95_percent_of_the_rigs(single, two_mass):
    # Measured: 40 of 40 good, the reduced mode within 3.4 % of the two-mass devices' structural mode
    # (median 0.2 %) and within 5e-5 of the single modes.
    cases = [*single, *two_mass[:20]]
    good = sum(r.reduced.verdict == "good" for _, r in cases)
    assert good >= 38, [(c.seed, r.reduced.structure, r.reduced.quality.reason) for c, r in cases
                        if r.reduced.verdict != "good"]


@pytest.mark.xfail(strict=True, reason="two-mass rig 0 (structural mode 31.1 Hz): its sign-safe mode is poor, the "
                                       "single-mode table's reduced+delay+pole is good (held-out 7.02) at 34.9 Hz, "
                                       "12 % off")
def test_good_reduced_models_of_two_mass_devices_are_within_5_percent(two_mass):
    errors = {c.seed: abs(r.reduced.model.resonance_hz / c.truth.resonance_hz - 1)
              for c, r in two_mass if r.reduced.verdict == "good"}
    assert max(errors.values()) <= 0.05, {k: round(v, 3) for k, v in errors.items() if v > 0.05}


def _resolved(case, result, mode) -> bool:
    """The protocol resolves ``mode`` of the true device: at least 5 usable bins across its half-power
    band f (1 -+ zeta), that band above the sensor's AC coupling."""
    from sysid.identification.bins import usable_bins

    lo, hi = mode.frequency_hz * (1 - mode.damping_ratio), mode.frequency_hz * (1 + mode.damping_ratio)
    f = result.fr.f_hz[usable_bins(result.fr)]
    corner = case.rig.highpass_hz or 0.0
    return bool(np.sum((f >= max(lo, corner)) & (f <= hi)) >= 5 and lo >= corner)


def test_the_full_model_where_the_data_carry_it(two_mass):
    # Wherever the protocol resolves the hand's mode and the structural one, both modes within 3 %
    # in at least 90 % of the rigs; a full model is good only with its modes within 2 sigma of the
    # truth; where its hand's mode is not resolved the verdict's numbers say which bins it needs.
    resolved, good_off, unsaid = [], [], []
    for case, result in two_mass:
        full, modes = result.full, case.rig.plant.modes()
        errors = (np.abs(np.array(full.resonances_hz) / [m.frequency_hz for m in modes] - 1)
                  if full.model is not None and len(full.resonances_hz) == 2 else None)
        if all(_resolved(case, result, m) for m in modes):
            resolved.append((case.seed, None if errors is None else float(errors.max()), full.verdict))
        if full.verdict == "good":
            z = np.abs(np.array(full.resonances_hz) - [m.frequency_hz for m in modes]) / full.resonance_uncertainties_hz
            if z.max() > 2:
                good_off.append((case.seed, np.round(z, 2)))
        if full.model is not None and full.quality.numbers.get("hand_mode_resolved") is False \
                and "would need" not in full.quality.numbers.get("hand_mode", ""):
            unsaid.append(case.seed)
    print("resolved:", resolved)  # their count and accuracy: test_both_modes_within_3_percent_where_resolved
    print("good but beyond 2 sigma:", good_off)  # test_a_good_full_model_is_within_2_sigma
    assert not unsaid, unsaid


@pytest.mark.xfail(strict=True, reason="4 good full models have a mode beyond 2 sigma of the truth: rigs 4, 14, 18, "
                                       "47 at 3.72, 5.85, 2.00, 2.44 sigma (the held-out scaling of the "
                                       "uncertainties does not reach them)")
def test_a_good_full_model_is_within_2_sigma(two_mass):
    good_off = []
    for case, result in two_mass:
        full, modes = result.full, case.rig.plant.modes()
        if full.verdict == "good":
            z = np.abs(np.array(full.resonances_hz) - [m.frequency_hz for m in modes]) / full.resonance_uncertainties_hz
            if z.max() > 2:
                good_off.append((case.seed, np.round(z, 2)))
    assert not good_off, good_off


@pytest.mark.xfail(strict=True, reason="7 of the 48 two-mass rigs' protocols resolve both modes (5 usable bins "
                                       "across each half-power band above the AC coupling; 8 wanted), and 6 of "
                                       "those 7 have both modes within 3 % (rig 38's full model is unsupported; 90 % "
                                       "wanted)")
def test_both_modes_within_3_percent_where_resolved(two_mass):
    resolved = [(c, r) for c, r in two_mass if all(_resolved(c, r, m) for m in c.rig.plant.modes())]
    right = [c.seed for c, r in resolved if r.full.model is not None and len(r.full.resonances_hz) == 2
             and np.max(np.abs(np.array(r.full.resonances_hz) / [m.frequency_hz for m in c.rig.plant.modes()] - 1))
             <= 0.03]
    assert len(resolved) >= 8 and len(right) >= 0.9 * len(resolved), ([c.seed for c, _ in resolved], right)
