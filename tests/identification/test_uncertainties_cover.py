"""The stated 1-sigma covers the truth (issue 24): 2 sigma holds the true parameter or resonance for at
least 80 % of the figures, over 30 devices with friction, quantisation and the paper's sweep.

The devices, their logs and what "the truth" of each figure is (the device's linear part: a model
without friction cannot carry the friction, and its uncertainty must include that error) are those of
:mod:`tests.identification.coverage`. Each device's five sweeps are fitted as ``teleid fit`` fits
them, nothing declared; counted are the reduced model's mass, damping, stiffness, resonance and
damping ratio on a single mode, and on a two-mass master the full model's six parameters and two
modes where it was fitted as two masses.
"""

from __future__ import annotations

import numpy as np
import pytest

from sysid.identification.identify import identify
from tests.identification.coverage import devices, frequency_response, scored

pytestmark = pytest.mark.slow  # 30 devices simulated (friction: substeps or RK4) and fitted: ~5 min


@pytest.fixture(scope="module")
def rows():
    out = {}
    for name, rig in devices():
        result = identify(frequency_response(name, rig))
        out[name] = (result, scored(rig, result))
    return out


def test_two_sigma_covers_the_truth_for_80_percent_of_the_figures(rows):
    # Measured (the library as is: the HAC sandwich scaled by sqrt(held-out chi2 / noise floor)):
    # 149 of 172 (87 %): masses, stiffnesses and resonances 110 of 114, the damping figures 39 of 58
    # (every miss a damping above the truth: the friction's equivalent damping). Without the scaling 92
    # (53 %); a leave-one-record-out jackknife 12 (7 %: five replays of one sweep share every error
    # but the noise); a delete-a-block jackknife over the band 130 (76 %); the scaled sandwich with
    # each variance raised to the block jackknife's where larger, 162 (94 %, damping 49 of 58).
    # (/tmp scripts of the report; one twomass device is not fitted as two masses.)
    covered = total = 0
    for name, (result, figures) in rows.items():
        z = [(e - t) / s if s > 0 else np.inf for _, e, s, t in figures]
        covered += sum(abs(v) <= 2 for v in z)
        total += len(z)
        words = " ".join(f"{n} {v:+.1f}" for (n, *_), v in zip(figures, z, strict=True)) or "(not fitted as two masses)"
        print(f"{name}: reduced {result.reduced.verdict}, full {result.full.verdict}; (estimate - truth) / sigma: "
              f"{words}")
    print(f"2 sigma covers {covered} of {total} ({100 * covered / total:.0f} %)")
    assert total >= 150  # 20 single modes x 5 figures and most two-mass masters x 8
    assert covered >= 0.8 * total
