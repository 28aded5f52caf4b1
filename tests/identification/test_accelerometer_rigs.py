"""The identification on rigs like a commercial haptic master's accelerometer log, judged as the filter
that runs, on records it was not fitted to.

:func:`sysid.simulated_rig.random_accelerometer_rig` draws them: a single mode or a two-mass master
held by a hand, a drive pole near the mode, an accelerometer AC-coupled at 10-30 Hz and rolled off
at 1.5-3 times the mode, 1-4 ms of latency, either polarity, random binary drive. Each rig is fitted
as ``teleid fit`` fits it with its sensor's high-pass and low-pass declared, as a user who knows
the accelerometer declares them (``--sensor``; undeclared, the verdict takes the worse reading of
which factors are the sensor's), then its exported filter and the true device's reduced filter (the
exact mode, or the two-mass device's structural mode as a reduced model, behind the true
drive chain and seen through the true sensor) are both judged by ``teleid verify`` on three new
trials, over 0.8-1.25 times the true mode.
"""

import json

import numpy as np
import pytest

from sysid.cancellation.filter_design import reduced_from_truth
from sysid.cancellation.verify import VerifyOptions, verify
from sysid.chain import SensorHighpass, SensorLowpass
from sysid.identification.etfe import etfe, thin_response
from sysid.identification.identify import FitOptions, identify
from sysid.io.model_file import model_dict, model_document, model_from_dict
from sysid.io.recording import Recording, Trial
from sysid.models import ReducedModel
from sysid.simulated_rig import random_accelerometer_rig, simulate_rig
from sysid.waveforms import random_binary_wave
from tests.conftest import chain_of, known_sensor

pytestmark = pytest.mark.slow  # 20 rigs, each fitted and verified

SEEDS = range(20)


def _held_out(case, seed: int) -> Recording:
    n = case.command_n.shape[1]
    F = np.stack([random_binary_wave(n, 1, np.random.default_rng(900_000 + 13 * seed + i)) for i in range(3)])
    Y = simulate_rig(case.rig, F, case.fs_hz, rng=np.random.default_rng(800_000 + seed))
    return Recording(tuple(Trial(f"h{i}", F[i], Y[i]) for i in range(3)), case.fs_hz, output_kind="acceleration")


def _truth(case):
    """The true device's reduced filter behind its drive, seen through its sensor, as a model file."""
    rig = case.rig
    red = rig.plant if isinstance(rig.plant, ReducedModel) else reduced_from_truth(rig.plant)
    chain = chain_of(delay_s=rig.latency_s, drive_pole_hz=rig.drive_pole_hz,
                     highpass=(rig.highpass_hz, rig.highpass_order), lowpass=(rig.lowpass_hz, rig.lowpass_order),
                     gain=rig.sensor_gain)
    d = model_dict(None, red, sample_rate_hz=case.fs_hz, reduced_chain=chain)
    return model_from_dict({**d, "sensor": _sensor_keys(rig)})


def _sensor_keys(rig) -> dict:
    """MODEL.json's ``sensor`` of a fit given the rig's known high-pass and low-pass (``--sensor``):
    verify then reads the factors they settle as fitted, not under every reading."""
    return {"highpass_hz": rig.highpass_hz, "highpass_order": rig.highpass_order, "lowpass_hz": rig.lowpass_hz,
            "lowpass_order": rig.lowpass_order}


def _fitted(seed: int, delay):
    case = random_accelerometer_rig(seed)
    fr = thin_response(etfe(case.command_n, case.run(), case.fs_hz, output_kind="acceleration", estimator="auto"))
    sensor, settled = known_sensor(case.rig)
    result = identify(fr, FitOptions(delay=delay, sensor=sensor, settled=settled))
    document = model_document(result, provenance={}, sensor=_sensor_keys(case.rig))
    model = model_from_dict(json.loads(json.dumps(document)))
    return case, result.reduced, model


@pytest.fixture(scope="module")
def fitted():
    return {seed: _fitted(seed, None) for seed in SEEDS}


# Rigs on which the target is not reached, with what was measured: kept visible (a strict xfail
# fails the day the rig passes) instead of left out of the property. All three are two-mass masters
# whose reduced model is the sign-safe structural mode (Eq. 6 by consequence: Re(Ghat/Gf) <= 0.9 or
# |1 - Ghat/Gf| <= 0.4 on the band), good, but attenuating the held-out trials 0.46-0.63 times as
# much as the reference, the structural mode's residue (paper Eq. 7), which itself over-estimates
# the device between its antiresonance and its mode (Re(Ghat/Gf) up to 1.8-3.2 where the residual
# exceeds half the motion): it breaks the rule the fit keeps. (With Re <= 0.9 everywhere, rigs 6
# and 14 missed too, 0.40 and 0.42; rig 1's sign-safe mode was poor and the table's
# reduced+antiresonance row, 210 times the reference, was taken.)
KNOWN_MISSES: dict[int, str] = {
    1: "sign-safe structural mode 2.07 against Eq. 7's 4.46 (0.46)",
    9: "sign-safe structural mode 2.2 against Eq. 7's 4.23 (0.52)",
    13: "sign-safe structural mode 3.33 against Eq. 7's 5.31 (0.63)",
}


@pytest.mark.parametrize("seed", [pytest.param(s, marks=pytest.mark.xfail(reason=KNOWN_MISSES[s], strict=True))
                                  if s in KNOWN_MISSES else s for s in SEEDS])
def test_the_exported_filter_predicts_held_out_trials_as_the_true_devices_does(fitted, seed):
    # Targets: on every rig the exported filter attenuates the held-out trials' motion around the mode
    # at least 80 % as much as the true device's reduced filter does, no fitted sensor corner lies
    # inside the fit band (declared ones are the sensor's), and the verdict is good.
    case, red, model = fitted[seed]
    held = _held_out(case, case.seed)
    f0 = case.truth.resonance_hz
    band = VerifyOptions(band_hz=(0.8 * f0, 1.25 * f0))
    ours, true = verify(model, held, band).data_median, verify(_truth(case), held, band).data_median
    lo, hi = red.band_hz
    hp, lp = (f if f is not None and not f.declared else None
              for f in (red.chain.get(SensorHighpass), red.chain.get(SensorLowpass)))
    # a fitted corner at the band's edge is at its bound, not inside (declared ones are given)
    inside = (hp is not None and hp.hz > lo * (1 + 1e-9)) or (lp is not None and lp.hz < hi * (1 - 1e-9))
    print(case.seed, type(case.rig.plant).__name__, f"{f0:.1f} Hz", red.structure, red.verdict,
          f"{ours:.3g} / {true:.3g} = {ours / true:.2f}")
    assert red.verdict == "good", red.quality.reason
    assert not inside, red.chain
    assert ours >= 0.8 * true, (red.structure, ours, true)


def test_the_same_logs_fitted_without_their_delay_are_never_good():
    failures = []
    for seed in SEEDS:
        _, red, _ = _fitted(seed, False)
        if red.verdict == "good":
            failures.append((seed, red.structure, red.quality.reason))
    assert not failures, failures
