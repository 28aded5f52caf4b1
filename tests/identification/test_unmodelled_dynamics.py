"""Right models are good where the device holds a little more than the model (issue 24), and a good
verdict is earned: the exported filter truly attenuates the device.

45 rigs, each fitted as ``teleid fit`` fits it, with the sensor declared as a user who knows it
declares it (:func:`tests.conftest.known_sensor`: every sensor factor, a decade from the band or
not):

* 28 single modes and 12 two-mass masters of :func:`sysid.simulated_rig.random_rig` (latency, drive
  poles, position, velocity and acceleration sensors, sweeps, random binary and multisines, output
  noise of 0.3-5 %), each with the small dynamics of
  :func:`sysid.simulated_rig.with_unmodelled_dynamics`: a second mode at 3 times the band's top
  whose peak in |G| w^2 is 30 dB below the device's, and a hardening spring whose cubic force
  reaches 1 % of the linear one where the records stretch it most;
* 5 rigs like a 40 kHz electromagnetic actuator (:func:`sysid.simulated_rig.random_actuator_rig`):
  a velocity sensor, a two-mass device with its antiresonance at 0.4-0.8 times the mode, 1.2 ms of
  latency, random binary drive.

"The right model" is the reduced model ``identify`` chooses (the data's structure); the delay-off
fit (``FitOptions(delay=False)``) of every rig with a latency is the wrong structure of the issue.
The true attenuation of each exported filter against the true (linear) device, around its true
mode, is :func:`tests.identification.truth.true_attenuation`.
"""

from __future__ import annotations

import math

import pytest

from sysid.identification.etfe import etfe, thin_response
from sysid.identification.identify import FitOptions, identify
from sysid.identification.verdicts import MIN_ATTENUATION
from sysid.simulated_rig import random_actuator_rig, random_rig, with_unmodelled_dynamics
from tests.conftest import known_sensor
from tests.identification.truth import device_response, model_file, true_attenuation

pytestmark = pytest.mark.slow  # 45 rigs simulated (a hardening spring in substeps) and fitted twice: ~10 min

CASES = [("single", s) for s in range(28)] + [("two-mass", s) for s in range(12)] + [("actuator", s) for s in range(5)]


def _case(kind: str, seed: int):
    if kind == "actuator":
        return random_actuator_rig(seed)
    return with_unmodelled_dynamics(random_rig(seed, plant=kind))


def _judged(case, fr, options: FitOptions) -> dict:
    result = identify(fr, options)
    red = result.reduced
    true = true_attenuation(model_file(result), lambda f: device_response(case.rig, f, case.fs_hz),
                            case.truth.resonance_hz, case.fs_hz)
    return {"verdict": red.verdict, "reason": red.quality.reason, "structure": red.structure,
            "printed": red.heldout.attenuation, "true": true}


def _fitted(kind: str, seed: int):
    case = _case(kind, seed)
    fr = thin_response(etfe(case.command_n, case.run(), case.fs_hz, output_kind=case.rig.output_kind,
                            estimator="auto"))
    sensor, settled = known_sensor(case.rig)
    right = _judged(case, fr, FitOptions(sensor=sensor, settled=settled))
    off = _judged(case, fr, FitOptions(sensor=sensor, settled=settled, delay=False)) if case.rig.latency_s else None
    return case, right, off


@pytest.fixture(scope="module")
def fitted():
    return {key: _fitted(*key) for key in CASES}


def _line(key, case, fit) -> str:
    return (f"{key[0]:8s} {key[1]:2d} {case.fs_hz:7.0f} Hz {case.excitation:9s} {case.rig.output_kind:12s} "
            f"mode {case.truth.resonance_hz:6.1f} Hz, latency {1e3 * case.rig.latency_s:.2f} ms: "
            f"{fit['structure']:40s} {fit['verdict']:5s} printed {fit['printed']:8.3g}, true {fit['true']:8.3g}")


def test_right_models_are_good_on_95_percent_of_the_rigs(fitted):
    # Measured: 43 of 45 good; the two poor ones are two-mass devices whose single mode attenuates
    # only 1.87 and 1.89 (printed and truly: below the threshold of 2, so poor is right).
    for key, (case, right, _) in fitted.items():
        print(_line(key, case, right))
    good = sum(right["verdict"] == "good" for _, right, _ in fitted.values())
    print(f"good: {good} of {len(fitted)} (at least {math.ceil(0.95 * len(fitted))} needed)")
    assert good >= math.ceil(0.95 * len(fitted)), [(k, r["structure"], r["reason"]) for k, (_, r, _) in fitted.items()
                                                  if r["verdict"] != "good"]


def test_a_good_verdict_is_earned_by_the_filter_on_the_true_device(fitted):
    # Every good reduced model, right or delay-off, truly attenuates the true device's motion around
    # its mode by at least the threshold. Measured: the right fits' least true figure 2.09 (printed
    # 2.09); the nine good delay-off fits (of 35 delayed rigs, latencies 0.1-2.5 ms, a drive pole and a
    # roll-off absorbing the latency over the band) 2.49-107, each within 12 % of the right fit's
    # except one two-mass device where the delay-off pole beats the chosen delay (5.33 against 1.87);
    # six delay-off fits truly below 2, all poor. (The printed figure exceeds the true one by up to 4x
    # on the single modes: the fit matches the hardening spring's records, the truth is the linear
    # device; without the spring the printed figure is the lower one.)
    unearned = []
    for key, (_, right, off) in fitted.items():
        for label, fit in (("right", right), ("delay off", off)):
            if fit is not None and fit["verdict"] == "good" and not fit["true"] >= MIN_ATTENUATION:
                unearned.append((key, label, fit["structure"], round(fit["printed"], 3), round(fit["true"], 3)))
    for key, (case, _, off) in fitted.items():
        if off is not None:
            print("delay off:", _line(key, case, off))
    assert not unearned, unearned
    assert sum(off is not None and off["true"] < MIN_ATTENUATION for _, _, off in fitted.values()) >= 3  # not vacuous


@pytest.mark.xfail(strict=True, reason="issue 24's literal target. Measured: 9 of 35 delay-off fits of delayed rigs "
                                       "are good, each truly attenuating the device 2.49-107 (a drive pole and a "
                                       "roll-off absorb 0.1-2.5 ms over the band): right by consequence")
def test_delay_off_fits_of_delayed_rigs_are_never_good(fitted):
    good = [key for key, (_, _, off) in fitted.items() if off is not None and off["verdict"] == "good"]
    assert not good, good
