"""Eq. 6's sign rule judged by its consequence (issue 24): an exact model passes it but by chance, and
an over-estimate fails it exactly where it costs the attenuation the verdict asks for.

The exact model is the truth in place of the fitted model: the rig's exact sampled response
(:func:`sysid.simulated_rig.rig_response`, position-normalised as the ETFE is), smoothed as the ETFE
was, against the smoothed ETFE of the rig's noisy records with its 1-sigma, as
:func:`sysid.identification.reduced_fit` calls :func:`sysid.identification.verdicts.sign_check`,
the violations counted around the mode (0.8-1.25 times the true resonance) on the bins of the
default band of the true mode (0.5-4 times it). 42 single-mode rigs: 30 of
:func:`sysid.simulated_rig.random_rig` (every sensor, protocol and rate) and the first 12 single modes of
:func:`sysid.simulated_rig.random_accelerometer_rig`, each with output noise of 10-200 %
of its noise-free output's spread: the ETFE's relative 1-sigma at the mode from 0.1 % to 6 %.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sysid.identification.bins import Bins, usable_bins
from sysid.identification.etfe import etfe, smoothed_model, thin_response
from sysid.identification.verdicts import MIN_ATTENUATION, sign_check
from sysid.models import ReducedModel
from sysid.simulated_rig import random_accelerometer_rig, random_rig, rig_response, simulate_rig

pytestmark = pytest.mark.slow  # 42 rigs simulated: ~3 min

ORDER = {"position": 0, "velocity": 1, "acceleration": 2}


def _noisier(case, seed: int):
    """Output noise of 10-200 % of the noise-free output's spread (log-uniform in ``seed``)."""
    rel = float(np.exp(np.random.default_rng(33_000 + seed).uniform(np.log(0.1), np.log(2.0))))
    clean = simulate_rig(replace(case.rig, noise_rms=0.0), case.command_n, case.fs_hz)
    return replace(case, rig=replace(case.rig, noise_rms=rel * float(np.std(clean))), noise_rel=rel)


def _cases():
    out = [_noisier(random_rig(s), s) for s in range(30)]
    single = [s for s in range(40) if isinstance(random_accelerometer_rig(s).rig.plant, ReducedModel)][:12]
    return out + [_noisier(random_accelerometer_rig(s), 100 + s) for s in single]


def _checked(case) -> dict:
    """The sign check of the exact model, and of it times 1.4 and 1.6, around the mode."""
    fr = thin_response(etfe(case.command_n, case.run(), case.fs_hz, output_kind=case.rig.output_kind, estimator="auto"))
    usable = usable_bins(fr)
    f0 = case.truth.resonance_hz
    bins = Bins.of(fr, (0.5 * f0, min(4 * f0, float(fr.f_hz[usable][-1]))), usable)
    n = ORDER[case.rig.output_kind]
    exact = smoothed_model(fr, bins.f_hz, lambda f: rig_response(case.rig, f, case.fs_hz) / (2j * np.pi * f) ** n)
    sd = bins.sigma / np.sqrt(bins.smooth_bins)
    at = (bins.f_hz >= 0.8 * f0) & (bins.f_hz <= 1.25 * f0)
    counts = {g: int(np.sum(sign_check(bins.smoothed, sd, g * exact, MIN_ATTENUATION)["violating"] & at))
              for g in (1.0, 1.4, 1.6)}
    ratio = exact[at] / bins.smoothed[at]
    relative_sd = np.abs(exact[at]) * sd[at] / np.abs(bins.smoothed[at]) ** 2
    return {"bins": int(at.sum()), "counts": counts, "error": float(np.max(np.abs(1 - ratio))),
            "sd": float(np.median(relative_sd)), "per_bin": int(np.sum(ratio.real - 2 * relative_sd > 1.05))}


@pytest.fixture(scope="module")
def checked():
    return [(case, _checked(case)) for case in _cases()]


def test_an_exact_model_fails_the_sign_rule_by_chance_in_under_5_percent_of_cases(checked):
    # Measured: 0 of 42 (the largest error of the exact model against the smoothed ETFE at a bin
    # around the mode 43 %, its 1-sigma at most 6 %). The former per-bin reading (Re(Ghat/G) above
    # 1.05 at 2 sigma) fails 0 of them with the model smoothed as the ETFE was, 8 without.
    for case, c in checked:
        print(f"{case.seed:6d} {case.excitation:9s} {case.rig.output_kind:12s} mode {case.truth.resonance_hz:6.1f} Hz, "
              f"noise {100 * case.noise_rel:5.1f} %: {c['bins']:3d} bins, max |1 - Ghat/G| {c['error']:.3f}, "
              f"median sd {c['sd']:.4f}; violations exact {c['counts'][1.0]}, x1.4 {c['counts'][1.4]}, "
              f"x1.6 {c['counts'][1.6]}; per-bin 1.05 rule {c['per_bin']}")
    failed = [case.seed for case, c in checked if c["counts"][1.0] > 0]
    assert len(checked) >= 40
    assert len(failed) < 0.05 * len(checked), failed


def test_an_over_estimate_fails_where_it_costs_the_attenuation(checked):
    # The same exact model over-estimating by 60 % (an attenuation of 1/0.6 = 1.67, below 2) fails
    # around the mode in every case; by 40 % (2.5, above 2), in none. Measured: 42 and 0 of 42.
    assert all(c["counts"][1.6] > 0 for _, c in checked), [case.seed for case, c in checked if not c["counts"][1.6]]
    assert not any(c["counts"][1.4] for _, c in checked), [case.seed for case, c in checked if c["counts"][1.4]]
