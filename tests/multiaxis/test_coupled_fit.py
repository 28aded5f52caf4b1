"""The coupled reduced model on one simulated 3-axis device (the fast tier; many devices: test_coupled_science):
right models good with the true modes, delays and polarities, wrong ones never good."""

import numpy as np
import pytest

from sysid.errors import ParameterError
from sysid.identification.excitation import SweepDesign, swept_sine
from sysid.multiaxis.coupled_fit import CoupledFitOptions, fit_coupled
from sysid.multiaxis.excitation import for_axes
from sysid.multiaxis.mimo_response import matrix_response
from tests.identification.coupled_devices import Device, coupled_device, simulate

FS = 5000.0
DELAYS = (0.2e-3, 0.45e-3, 0.1e-3)
POLARITY = (1, -1, 1)


@pytest.fixture(scope="module")
def logs():
    """Three trials of a short sweep (200 -> 5 Hz in 1 s, 0.5 s to settle) per axis on a device whose
    strongest coupling is -10 dB, with the paper's noise and quantisation."""
    rng = np.random.default_rng(27)
    device = Device(coupled_device(-10.0, rng=rng), delays_s=DELAYS, polarity=POLARITY)
    force = for_axes(swept_sine(SweepDesign(f_start_hz=200.0, f_stop_hz=5.0, duration_s=1.0, tail_s=0.5)), 3).force_n
    return device, force, [simulate(device, force, FS, rng=rng) for _ in range(3)]


@pytest.fixture(scope="module")
def response(logs):
    _, force, x = logs
    return matrix_response([force] * 3, x, FS)


@pytest.fixture(scope="module")
def fit(response):
    return fit_coupled(response)


def test_the_right_model_is_good_with_the_true_modes(logs, fit):
    device = logs[0]
    assert fit.verdict == "good", fit.reason
    assert fit.structure == "coupled+delay"
    true = [m.frequency_hz for m in device.model.modes()]
    found = [m.frequency_hz for m in fit.model.modes()]
    np.testing.assert_allclose(found, true, rtol=0.01)  # the done-when line: modes within 1 %
    error_sigma = np.abs(np.array(found) - true) / np.array(fit.mode_uncertainties_hz)
    assert np.all(error_sigma < 5), error_sigma  # and within 5 of their own 1-sigma


def test_delays_and_polarities_come_from_the_data(fit):
    assert fit.chains.polarity == POLARITY and fit.polarity_source == "data"
    # 1 % of the 0.2 ms sample or 5 sigma, the larger: the delays are fixed to microseconds by the band's phase
    tol = np.maximum(2e-6, 5 * np.array(fit.delay_uncertainties_s))
    assert np.all(np.abs(np.array(fit.chains.delays_s) - DELAYS) <= tol), (fit.chains.delays_s, tol)


def test_every_row_was_tried_and_the_coupled_ones_predict_better(fit):
    assert set(fit.tried) == {"diagonal", "coupled", "diagonal+delay", "coupled+delay"}
    assert fit.tried["coupled+delay"] < 0.95 * min(fit.tried["diagonal"], fit.tried["diagonal+delay"])
    assert fit.heldout.method == "leave-one-record-out" and fit.heldout.n_records == 3


def test_a_diagonal_only_model_of_a_coupled_device_is_never_good(response):
    diagonal = fit_coupled(response, CoupledFitOptions(coupling=False))
    assert diagonal.structure.startswith("diagonal")
    assert diagonal.verdict == "poor" and "excluded, predicts held-out records better" in diagonal.reason
    assert diagonal.alternative is not None and diagonal.alternative.startswith("coupled")


def test_one_record_holds_nothing_out_and_is_never_good(logs):
    _, force, x = logs
    one = fit_coupled(matrix_response([force], x[:1], FS))
    assert one.heldout.method == "in-sample" and one.verdict == "poor" and "nothing was held out" in one.reason


def test_a_log_that_leaves_an_axis_out_is_never_good(logs):
    """The wrong N: two of the three axes logged; the third axis's segment moves them with no logged force."""
    _, force, x = logs
    two = matrix_response([force[:, :2]] * 3, [xi[:, :2] for xi in x], FS)
    assert two.quiet_motion > 3.0
    result = fit_coupled(two)
    assert result.verdict == "poor" and "no logged force acts" in result.reason


def test_declared_delays_are_held(response):
    declared = (0.3e-3, 0.3e-3, 0.3e-3)
    result = fit_coupled(response, CoupledFitOptions(delays_s=declared))
    assert result.chains.delays_s == declared and set(result.tried) == {"diagonal+delay", "coupled+delay"}


def test_per_axis_options_must_name_every_axis(response):
    with pytest.raises(ParameterError, match="delays_s gives 2 values for 3 axes"):
        fit_coupled(response, CoupledFitOptions(delays_s=(0.0, 0.0)))
