"""The 3-axis science checks (slow tier): simulated masters coupled from -30 to -6 dB, the paper's noise and
quantisation, both excitations (the paper's sweep on one axis at a time, a Hadamard multisine), three trials.

Each device is the exact zero-order-hold simulation of a CoupledModel behind a random delay per axis
(tests/identification/coupled_devices.py). Checked against the exact sampled response and the true modes:

* the diagonal of G within 1 dB and 5 deg on 99 % of the 1-200 Hz bins (what misses is the sweep's
  first 10 ms fade at 195-200 Hz); the off-diagonal entries above -30 dB of the diagonal within 3 dB
  and 15 deg on 80 % of their bins, and on every bin (to 1 %) where the estimate's own 3 sigma is
  inside that tolerance: above 100-150 Hz the paper's 1 N moves a -20 dB entry by less than an
  encoder count, and the estimate says so (its relative 1-sigma is 15-100 % there);
* the coupled model's mode frequencies within 1 %, its held-out coupled attenuation at least 80 % of
  the true model's on the same held-out records, and its verdict good;
* a diagonal-only model of a device coupled at -12 or -6 dB is never good;
* on the bundled testbeds (a two-mass master per axis held by a hand), the fitted coupled model is
  good and its filter raises the contact loop's predicted stable gain.
"""

import numpy as np
import pytest

from sysid.coupled import coupled_attenuation
from sysid.identification.excitation import MultisineDesign, SweepDesign, multisine, swept_sine
from sysid.multiaxis.coupled_fit import AxisChains, CoupledFitOptions, fit_coupled, sampled_response
from sysid.multiaxis.excitation import for_axes
from sysid.multiaxis.mimo_response import matrix_response
from tests.identification.coupled_devices import Device, coupled_device, simulate

pytestmark = pytest.mark.slow

FS = 5000.0
LEVELS_DB = (-30.0, -20.0, -12.0, -9.0, -6.0)
EXCITATIONS = {
    "sweep": lambda: for_axes(swept_sine(SweepDesign(tail_s=1.0)), 3),  # the paper's, 1 s to settle
    "multisine": lambda: for_axes(multisine(MultisineDesign(f_lo_hz=1.0, f_hi_hz=200.0, duration_s=4.0)), 3),
}
CASES = [(level, shape) for level in LEVELS_DB for shape in EXCITATIONS]


def _case(level, shape):
    rng = np.random.default_rng(int(1000 - 10 * level))
    device = Device(coupled_device(level, rng=rng), delays_s=tuple(rng.uniform(0.0, 1e-3, 3)),
                    polarity=(1, -1, 1) if level < -10 else (1, 1, 1))
    force = EXCITATIONS[shape]().force_n
    x = [simulate(device, force, FS, rng=rng) for _ in range(3)]
    return device, matrix_response([force] * 3, x, FS)


@pytest.fixture(scope="module")
def cases():
    out = {}
    for level, shape in CASES:
        device, mr = _case(level, shape)
        out[level, shape] = (device, mr, fit_coupled(mr))
    return out


def _truth(device, f):
    return sampled_response(device.model, f, FS, AxisChains(device.delays_s, device.polarity))


@pytest.mark.parametrize(("level", "shape"), CASES)
def test_the_response_matrix_is_within_the_tolerances(cases, level, shape):
    device, mr, _ = cases[level, shape]
    band = (mr.f_hz >= 1.0) & (mr.f_hz <= 200.0)
    G, sigma, T = mr.response[band], mr.uncertainty[band], _truth(device, mr.f_hz[band])
    db = np.abs(20 * np.log10(np.abs(G) / np.abs(T)))
    deg = np.abs(np.degrees(np.angle(G / T)))
    d = np.abs(np.einsum("kii->ki", T))
    relative = np.abs(T) / np.sqrt(d[:, :, None] * d[:, None, :])
    diag = np.broadcast_to(np.eye(3, dtype=bool), G.shape)
    off = ~diag & (relative > 10 ** (-30 / 20))
    assert np.mean((db <= 1.0) & (deg <= 5.0), where=diag) >= 0.99
    within = (db <= 3.0) & (deg <= 15.0)
    assert np.mean(within, where=off) >= 0.80
    claimed = off & (3 * sigma <= 0.26 * np.abs(G))  # 3 dB and 15 deg are a relative error of about 0.26
    assert np.mean(within, where=claimed) >= 0.99


@pytest.mark.parametrize(("level", "shape"), CASES)
def test_the_coupled_model_finds_the_modes_and_cancels_as_well_as_the_truth(cases, level, shape):
    device, mr, fit = cases[level, shape]
    assert fit.verdict == "good", fit.reason
    true = [m.frequency_hz for m in device.model.modes()]
    np.testing.assert_allclose([m.frequency_hz for m in fit.model.modes()], true, rtol=0.01)  # modes within 1 %
    assert fit.chains.polarity == device.polarity
    # the true model's held-out attenuation on the same records (each record's own H1, the fit band)
    sel = (mr.f_hz >= fit.band_hz[0]) & (mr.f_hz <= fit.band_hz[1])
    own = mr.records.subset(bins=np.flatnonzero(sel)).record_responses()
    T = _truth(device, mr.f_hz[sel])
    truth = np.median([np.median(coupled_attenuation(g, T)) for g in own])
    assert fit.heldout.attenuation_median >= 0.8 * truth, (fit.heldout.attenuation_median, truth)


@pytest.mark.parametrize("level", [-12.0, -6.0])
def test_a_diagonal_model_of_a_strongly_coupled_device_is_never_good(cases, level):
    _, mr, _ = cases[level, "sweep"]
    diagonal = fit_coupled(mr, CoupledFitOptions(coupling=False))
    assert diagonal.verdict != "good" and diagonal.structure.startswith("diagonal")


def test_the_bundled_3_axis_log_gives_a_good_coupled_model():
    """data/3-axis-testbed.h5 (mimo-loop's 3-axis testbed: a two-mass master per axis, coupled, held by a
    hand per axis): the reduced model of its structural modes is good and its filter attenuates the
    induced motion around them at least twofold on the data."""
    from sysid.cancellation.coupled_verify import verify_coupled
    from sysid.io.logs import read_log
    from sysid.io.model_file import coupled_model_document, coupled_model_from_dict
    from sysid.multiaxis.mimo_response import matrix_response_from_recording
    from tests.conftest import DATA

    rec = read_log(DATA / "3-axis-testbed.h5")
    mr = matrix_response_from_recording(rec)
    fit = fit_coupled(mr)
    assert fit.verdict == "good", fit.reason
    assert all(60.0 < m.frequency_hz < 85.0 for m in fit.model.modes())  # the structural modes, 70-74 Hz
    doc = coupled_model_document(fit, mr, provenance={}, axis_names=rec.axis_names, axis_units=rec.axis_units)
    report = verify_coupled(coupled_model_from_dict(doc), rec)
    assert report.data.coupled_at_modes >= 2.0


def test_the_fitted_filter_raises_the_contact_loops_stable_gain():
    """The pipeline on the strongly coupled bundled testbed (3-axis-strong, -8 dB; the paper's sweep one
    axis at a time, three trials, record's simulator): the fitted coupled filter's predicted stable
    gain (the generalised Nyquist criterion, sysid.teleoperation.coupled_nyquist.coupled_limit) is at
    least 3 times the standard loop's and at least 1.5 times that of N one-axis filters (its diagonal). A reduced
    model fitted evenly over its band over-estimates the master at its modes and lowered the gain
    (3.0 against 4.3 on 3-axis-strong): the structural peaks' emphasis and the sign rule are what
    this checks."""
    from sysid.cancellation.coupled_filter import export_coupled_filter, per_axis_filter
    from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
    from sysid.io.model_file import coupled_model_document, coupled_model_from_dict
    from sysid.simulated_rig import simulate_axes_master
    from sysid.teleoperation.coupled_nyquist import coupled_limit

    tb = BUNDLED_COUPLED_TESTBEDS["3-axis-strong"]
    force = EXCITATIONS["sweep"]().force_n
    x = simulate_axes_master(tb, np.tile(force, (3, 1, 1)), FS, rng=np.random.default_rng(1))
    mr = matrix_response([force] * 3, list(x), FS)
    fit = fit_coupled(mr)
    assert fit.verdict == "good", fit.reason
    doc = coupled_model_document(fit, mr, provenance={}, axis_names=("x", "y", "z"), axis_units=(("m", "N"),) * 3)
    filt = export_coupled_filter(coupled_model_from_dict(doc)).filter
    standard = coupled_limit(tb).coupled.lambda_max
    coupled = coupled_limit(tb, cancel=filt.system).coupled.lambda_max
    per_axis = coupled_limit(tb, cancel=per_axis_filter(filt).system).coupled.lambda_max
    assert tb.coupling_db() >= -10.0
    assert coupled >= 3.0 * standard, (coupled, standard)
    assert coupled >= 1.5 * per_axis, (coupled, per_axis)
