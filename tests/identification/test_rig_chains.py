"""Identification through a rig's measurement chain (issue 11): random simulated rigs with latency,
drive poles, velocity and acceleration sensors (AC-coupled or not) and every excitation kind.

The rigs come from :func:`sysid.simulated_rig.random_rig` (single mode at 30-400 Hz; the draws are
listed in its docstring), seeds 0-23 taken in order, none left out. Each is identified as
``teleid fit --model reduced`` does it: the ETFE with the automatic estimator, thinned, then
:func:`sysid.identification.identify.identify`.
"""

import numpy as np
import pytest

from sysid.identification.etfe import etfe, thin_response
from sysid.identification.identify import FitOptions, identify
from sysid.identification.reduced_fit import fit_reduced
from sysid.simulated_rig import random_rig
from tests.conftest import known_sensor

SEEDS = range(24)


pytestmark = pytest.mark.slow  # the 24 random rigs and their fits


@pytest.fixture(scope="module")
def identified():
    """(case, Identification, fit with the delay switched off or None) for every seed."""
    out = []
    for seed in SEEDS:
        case = random_rig(seed)
        fr = thin_response(etfe(case.command_n, case.run(), case.fs_hz, output_kind=case.rig.output_kind,
                                estimator="auto"))
        # the sensor declared as a user who knows it declares it (issue 24: undeclared, the verdict
        # takes the worse reading of which factors are the sensor's)
        sensor, settled = known_sensor(case.rig)
        result = identify(fr, FitOptions(model="reduced", sensor=sensor, settled=settled))
        off = None
        if case.truth.latency_s > 0:
            off = fit_reduced(result.fr, result.context, full=result.full, delay=False)
        out.append((case, result, off))
    return out


def test_the_rigs_cover_the_issue(identified):
    # The property must hold over the variety the issue names, not over an easy subset.
    cases = [c for c, _, _ in identified]
    assert {c.rig.output_kind for c in cases} == {"position", "velocity", "acceleration"}
    assert {c.excitation for c in cases} >= {"log", "linear", "binary", "multisine"}
    assert any(c.rig.drive_pole_hz for c in cases) and any(c.rig.drive_pole_hz is None for c in cases)
    assert any(c.rig.highpass_hz for c in cases)
    latencies = [c.truth.latency_s for c in cases]
    assert min(latencies) == 0.0 and max(latencies) > 2.5e-3


def test_reduced_model_delay_and_verdict_on_random_rigs(identified):
    # Issue 11's targets per rig: resonance within 3 %, damping ratio within 20 %, delay within
    # 0.1 ms, verdict "good". Measured on these 24: resonance <= 0.0014 %, damping ratio <= 0.15 %,
    # delay <= 0.016 ms; chi_rms 0.95-2.01.
    failures = []
    for case, result, _ in identified:
        red, truth = result.reduced, case.truth
        errors = (red.model.resonance_hz / truth.resonance_hz - 1, red.model.damping_ratio / truth.damping_ratio - 1,
                  red.chain.delay_s - truth.effective_delay_s)
        print(case.seed, case.excitation, case.rig.output_kind, red.structure, [f"{e:+.2e}" for e in errors],
              red.verdict, f"chi {red.quality.numbers['chi_rms']:.2f}")
        # none of these sensors rolls off: the low-pass rung is not chosen (nor tried: every fit is good)
        if not (abs(errors[0]) <= 0.03 and abs(errors[1]) <= 0.2 and abs(errors[2]) <= 1e-4 and red.verdict == "good"
                and "lowpass" not in red.structure):
            failures.append((case.seed, errors, red.verdict))
    assert not failures, failures


def test_a_structure_without_the_delay_is_good_only_where_it_predicts_as_well(identified):
    # The same logs with the delay switched off, on every rig that has a latency. Where the lags of a
    # drive pole, a roll-off and a low-pass above the band reproduce a short delay to the noise
    # (measured on 4 of 18: 0.15-1 ms, held-out attenuation 185-1700) the model is right for the
    # filter and may be good, but only when no delayed structure predicts held-out records better
    # (else the verdict names the delay); the others are poor (measured 14 of 18).
    offs = [(case, off) for case, _, off in identified if off is not None]
    assert len(offs) >= 15
    for case, off in offs:
        if off.verdict == "good":
            assert off.fitted.alternative is None, (case.seed, off.fitted.alternative)
            assert case.truth.latency_s <= 1e-3, (case.seed, case.truth.latency_s)
    assert sum(off.verdict != "good" for _, off in offs) >= 12


def test_resonance_uncertainty_covers_the_error(identified):
    # The true resonance within the reported 2 sigma on at least 90 % of the rigs (HAC covariance,
    # sysid.identification.uncertainty). Measured: 24 of 24, z = |error|/sigma 0.04-1.63. Also check
    # that sigma is not simply huge: the median z is at least a tenth.
    z = np.array([abs(r.reduced.model.resonance_hz - c.truth.resonance_hz) / r.reduced.resonance_uncertainty_hz
                  for c, r, _ in identified])
    print(np.round(np.sort(z), 2))
    assert np.mean(z <= 2.0) >= 0.9, z
    assert np.median(z) >= 0.1, z


def test_the_exported_filter_is_the_model_the_fit_compared(identified):
    # fit, export and verify cannot drift: for a position output (no sensor dynamics) the reduced
    # model as the fit compared it with the ETFE is, to rounding, the response of the filter
    # Chain.filter makes from MODEL.json's chain; and the chain survives the file.
    from sysid.io.model_file import model_document, model_from_dict

    checked = 0
    for case, result, _ in identified:
        red = result.reduced
        if case.rig.output_kind != "position":
            continue
        # a fitted delay, pole or high-pass (also a delay fitted at zero) is the exact sampled chain
        assert red.filter_method == ("tustin" if red.structure == "reduced" else "zoh"), red.structure
        f = np.geomspace(*red.band_hz, 50)
        compared = red.chain.response(red.model, f, case.fs_hz, output_kind="position", method=red.filter_method)
        filt = red.chain.filter(red.model, case.fs_hz, method=red.filter_method)
        assert filt.method == red.filter_method
        # rtol: the filter's coefficients come from a Vandermonde solve (measured <= 1e-9)
        np.testing.assert_allclose(filt.response(f), compared, rtol=1e-7)
        doc = model_document(result, write_full=False, provenance={})
        mf = model_from_dict(doc)
        assert mf.reduced_chain.to_dict() == red.chain.to_dict() and mf.reduced_verdict == red.verdict
        assert mf.reduced_filter_method == red.filter_method
        # a delay not fitted, or at its bound, has no uncertainty (at_bound names the bound instead)
        sd, red_doc = doc["reduced"]["delay_uncertainty_s"], doc["reduced"]
        assert red_doc["quality"]["chi_rms"] > 0
        if "+delay" in red_doc["structure"] and "delay_s" not in red_doc["at_bound"]:
            assert sd > 0, (case.seed, red_doc["structure"])
        else:
            assert sd is None, (case.seed, red_doc["structure"], sd)
        checked += 1
    assert checked >= 5
