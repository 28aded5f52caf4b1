"""One record: split into its halves for the held-out check where both halves excite the same bins
(a random drive), or, where they cannot (a sweep's halves cover different frequencies), nothing is
held out and no verdict is good."""

import numpy as np

from sysid.identification.etfe import etfe, thin_response
from sysid.identification.excitation import BinaryDesign, SweepDesign, random_binary, swept_sine
from sysid.identification.identify import identify
from sysid.simulated_rig import simulate_master
from sysid.testbed import DEFAULT_TESTBED


def _one_record(exc, seed: int = 4):
    x = simulate_master(DEFAULT_TESTBED, exc.force_n, exc.sample_rate_hz, rng=np.random.default_rng(seed))
    return etfe(exc.force_n, x, exc.sample_rate_hz, estimator="auto")


def test_a_random_record_is_held_out_half_against_half():
    fr = _one_record(random_binary(BinaryDesign(duration_s=12.0)))
    assert fr.halves and fr.n_trials == 2 and fr.records.n_records == 2
    assert fr.df_hz == 5000.0 / (12.0 * 5000.0 // 2)  # each half a record of 6 s
    result = identify(thin_response(fr))
    red = result.reduced
    assert red.heldout.method == "leave-one-record-out" and len(red.heldout.per_record) == 2
    assert abs(red.model.resonance_hz / 72.0 - 1) < 0.03
    assert red.verdict == "good", red.quality.reason


def test_a_sweep_is_not_split_and_nothing_held_out_is_never_good():
    fr = _one_record(swept_sine(SweepDesign()))
    assert not fr.halves and fr.n_trials == 1
    result = identify(thin_response(fr))
    for model in (result.reduced, result.full):
        assert model.heldout is None or model.heldout.method == "in-sample"
        assert model.verdict != "good"
    assert "nothing was held out" in result.reduced.quality.reason
