"""A sensor split declared or shown (issue 24): where the data cannot tell whether a shape at the band's
edge is the sensor's or the device's, the printed attenuation is that of the worse reading, and no
higher than what the exported filter truly does in either world.

Accelerometer rigs (:func:`sysid.simulated_rig.random_accelerometer_rig`: a single mode or a
two-mass master at 100-300 Hz, a drive pole near the mode, 1-4 ms of latency, either polarity,
random binary drive), each with one undeclared sensor factor at the edge of the band the fit chooses
(found by a first fit with the factor declared): a high-pass (the rig's order) at 0.3-0.7 times the
band's lower edge, or a 2nd-order low-pass at 1-2 times its upper edge; the rig's other sensor
filter is declared. And the issue's example: a 280 Hz mode with damping ratio 0.3 behind a 600 Hz
drive roll-off and 0.5 ms, an accelerometer AC-coupled at 20 Hz and anti-aliased at 1.2 kHz (both
undeclared), polarity reversed, random binary drive.

The logs are one; the truth is two (or, for the example's two factors, four): (a) the factor is the
sensor's, and the loop's encoder does not see it: the true device is the mode behind the drive;
(b) the device itself has that shape: the true device carries it too. In every world the exported
filter's true attenuation around the true mode is :func:`tests.identification.truth.true_attenuation`
(exact responses). The targets, in every world: the printed figure (the fit's held-out attenuation
under the worse reading, as the summary prints it) at most 1.25 times the true one, and "good" only
where the true one reaches the threshold.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from cli.fit_summary import summary
from sysid.chain import Chain, SensorHighpass, SensorLowpass
from sysid.identification.etfe import etfe, thin_response
from sysid.identification.identify import FitOptions, identify
from sysid.identification.verdicts import MIN_ATTENUATION
from sysid.io.model_file import units_for_log
from sysid.models import ReducedModel
from sysid.simulated_rig import Rig, RigCase, random_accelerometer_rig, rig_truth, simulate_rig
from sysid.waveforms import random_binary_wave
from tests.identification.truth import device_chain, device_response, model_file, true_attenuation

pytestmark = pytest.mark.slow  # 17 rigs, 33 fits: ~6 min

OVERSTATEMENT = 1.25  # the printed figure at most this times the true one

CASES = ["example"] + [f"{kind}{seed}" for seed in range(8) for kind in ("highpass", "lowpass")]

# Cases on which the target is not reached, with what was measured: kept visible (a strict xfail
# fails the day the case passes). All three are two-mass devices: their reduced model is the
# sign-safe fit with the full model's chain, and that full model (poor: 24-35 % beyond the noise,
# its hand's mode moved up to mimic the high-pass) fitted no high-pass, so the split has nothing to
# question; the sign-safe model absorbs the high-pass's phase and is good in world (b) alone.
KNOWN_MISSES = {
    "highpass1": "printed 2.34 (good), world (a) truly 1.72, (b) 2.47: no high-pass fitted, none questioned",
    "highpass3": "printed 2.10 (good), world (a) truly 1.36, (b) 2.22: no high-pass fitted, none questioned",
    "highpass6": "printed 2.70 (good), world (a) truly 1.59, (b) 2.69: no high-pass fitted, none questioned",
}


def _declared(*factors) -> Chain:
    return Chain(tuple(replace(f, declared=True) for f in factors))


def _fit(case, sensor: Chain, settled):
    fr = thin_response(etfe(case.command_n, case.run(), case.fs_hz, output_kind="acceleration", estimator="auto"))
    return fr, identify(fr, FitOptions(sensor=sensor, settled=frozenset(settled)))


def _example() -> RigCase:
    fs, n, trials = 5000.0, 10_000, 5
    rig = Rig(plant=ReducedModel.from_resonance(0.05, 280.0, 0.3), drive_rolloff_hz=600.0, latency_s=0.5e-3,
              output_kind="acceleration", sensor_gain=-1 / 9.81, highpass_hz=20.0, highpass_order=1,
              lowpass_hz=1200.0, lowpass_order=2)
    command = np.stack([random_binary_wave(n, 1, np.random.default_rng(60_000 + i)) for i in range(trials)])
    rig = replace(rig, noise_rms=0.01 * float(np.std(simulate_rig(rig, command, fs))))
    return RigCase(rig=rig, truth=rig_truth(rig), fs_hz=fs, command_n=command, excitation="binary", f_lo_hz=0.0,
                   f_hi_hz=fs / 2, duration_s=2.0, hold_samples=1, periods=0, noise_rel=0.01, seed=60_000)


def _placed(kind: str, seed: int):
    """The accelerometer rig with its factor of ``kind`` moved to the band's edge, undeclared; the
    other sensor filter declared; the band, and the factor's place relative to it."""
    case = random_accelerometer_rig(seed)
    rig = case.rig
    hp, lp = SensorHighpass(rig.highpass_hz, rig.highpass_order), SensorLowpass(rig.lowpass_hz, rig.lowpass_order)
    _, first = _fit(case, _declared(hp, lp), {"highpass_hz", "lowpass_hz"})
    lo, hi = first.reduced.band_hz
    u = np.random.default_rng(70_000 + seed + (0 if kind == "highpass" else 500)).uniform(
        *((0.3, 0.7) if kind == "highpass" else (1.0, 2.0)))
    rig = replace(rig, highpass_hz=u * lo) if kind == "highpass" else \
        replace(rig, lowpass_hz=min(u * hi, 0.49 * case.fs_hz), lowpass_order=2)
    clean = simulate_rig(replace(rig, noise_rms=0.0), case.command_n, case.fs_hz)
    rig = replace(rig, noise_rms=case.noise_rel * float(np.std(clean)))
    other, settled = (_declared(lp), {"lowpass_hz"}) if kind == "highpass" else (_declared(hp), {"highpass_hz"})
    where = f"{u:.2f} x the band's edge ({lo:.4g}-{hi:.4g} Hz)"
    return replace(case, rig=rig, truth=rig_truth(rig)), other, settled, where


def _worlds(case, kinds) -> dict:
    """The true attenuation's device in each world: (a) the factors the sensor's, (b) the device's."""
    rig, fs = case.rig, case.fs_hz
    shapes = {"highpass": SensorHighpass(rig.highpass_hz, rig.highpass_order),
              "lowpass": SensorLowpass(rig.lowpass_hz, rig.lowpass_order)}
    out = {"(a) the sensor's": lambda f: device_response(rig, f, fs)}
    for combo in [kinds] if len(kinds) == 1 else [(kinds[0],), (kinds[1],), kinds]:
        chain = device_chain(rig, *(shapes[k] for k in combo))
        out[f"(b) the device's {' and '.join(combo)}"] = lambda f, chain=chain: device_response(rig, f, fs, chain)
    return out


PRINTED = re.compile(r"held-out records' motion around the mode \S+ Hz by (?:noise-limited: at least )?([0-9.e+-]+)")


def _judged(name: str) -> dict:
    if name == "example":
        case, sensor, settled, kinds, where = _example(), Chain(), set(), ("highpass", "lowpass"), "the issue's"
    else:
        kind = name.rstrip("0123456789")
        case, sensor, settled, where = _placed(kind, int(name[len(kind):]))
        kinds = (kind,)
    fr, result = _fit(case, sensor, settled)
    red = result.reduced
    printed = float(PRINTED.search(summary(result, fr, units_for_log("m", "N"), [])).group(1))
    model = model_file(result)
    true = {label: true_attenuation(model, device, case.truth.resonance_hz, case.fs_hz)
            for label, device in _worlds(case, kinds).items()}
    return {"case": case, "where": where, "structure": red.structure, "verdict": red.verdict, "printed": printed,
            "heldout": red.heldout.attenuation, "readings": red.heldout.readings, "true": true}


@pytest.fixture(scope="module")
def judged():
    out = {name: _judged(name) for name in CASES}
    for name, j in out.items():
        truly = ", ".join(f"{w} {a:.3g}" for w, a in j["true"].items())
        print(f"{name:10s} mode {j['case'].truth.resonance_hz:6.1f} Hz, the factor at {j['where']}: "
              f"{j['structure']:45s} {j['verdict']:5s} printed {j['printed']:.3g}; truly {truly}")
    return out


def _cases():
    return [pytest.param(n, marks=pytest.mark.xfail(reason=KNOWN_MISSES[n], strict=True)) if n in KNOWN_MISSES else n
            for n in CASES]


@pytest.mark.parametrize("name", _cases())
def test_the_printed_attenuation_is_at_most_the_true_one_in_every_world(judged, name):
    # Measured: 0.23-1.02 times the truest world's on the 14 cases that pass (the low-passes: the
    # worse reading takes the drive pole as a sensor's too, 0.23-0.77); 1.36-1.70 on the known misses.
    j = judged[name]
    assert j["printed"] == pytest.approx(j["heldout"], rel=5e-3)  # the summary prints the headline, to 3 digits
    worst = min(j["true"].values())
    assert j["printed"] <= OVERSTATEMENT * worst, (j["structure"], j["readings"], j["true"])


@pytest.mark.parametrize("name", _cases())
def test_good_only_where_the_filter_truly_attenuates_in_every_world(judged, name):
    # Measured: the 5 good single-mode high-pass cases truly attenuate 2.71-6.38 in world (b) (and
    # 1.7e3-1.4e4 in (a)); every low-pass case and the example is poor.
    j = judged[name]
    if j["verdict"] == "good":
        assert min(j["true"].values()) >= MIN_ATTENUATION, j["true"]
