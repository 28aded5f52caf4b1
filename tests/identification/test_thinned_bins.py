"""A thinned ETFE bin is the mean over its group of DFT bins (:func:`sysid.identification.etfe.thin_response`):
the fits compare it with their model averaged over the same group (``responses(..., f_spread)``), not
with the model at the group's mean frequency, whose bias at a lightly damped mode is as large as the
noise of a held-out trial on a filter that attenuates it a thousandfold."""

import numpy as np
import pytest

from sysid.chain import Delay
from sysid.identification.fit import Context, Structure, responses

CONTEXT = Context(fs_hz=5000.0)
DELAYED = Structure.of("reduced", Delay)
THETA = np.array([np.log(1 / 0.02), np.log(170.0), np.log(0.034), 1.5e-3])  # 170 Hz, zeta 0.034, 1.5 ms


@pytest.mark.parametrize(("n", "corrected", "plain"), [(2, 1e-12, 1e-3), (3, 3e-5, 3e-3), (5, 3e-4, 1e-2)])
def test_the_model_of_a_thinned_bin_is_its_groups_mean(n, corrected, plain):
    # Groups of n DFT bins 0.5 Hz apart over 150-250 Hz, through the mode. Exact for two bins (the
    # mean of the model at f -+ s is the group's mean); the error of the two-point mean is of fourth
    # order in the spread, the plain value's of second (measured 1.3e-5 against 5.3e-3 for three
    # bins, 1.5e-4 against 1.5e-2 for five).
    df = 0.5
    members = 150.0 + df * np.arange(n)[None, :] + df * n * np.arange(40)[:, None]
    exact = responses(DELAYED, THETA, members.ravel(), CONTEXT)[0].reshape(members.shape).mean(axis=1)
    f, spread = members.mean(axis=1), members.std(axis=1)
    assert np.max(np.abs(responses(DELAYED, THETA, f, CONTEXT, spread)[0] / exact - 1)) <= corrected
    assert np.max(np.abs(responses(DELAYED, THETA, f, CONTEXT)[0] / exact - 1)) >= plain


def test_a_bin_of_one_dft_bin_is_the_model_at_its_frequency():
    f = np.linspace(150.0, 250.0, 50)
    spread = np.where(np.arange(f.size) % 2 == 0, 0.0, 0.2)  # every other bin thinned
    exact = responses(DELAYED, THETA, f, CONTEXT)[0]
    model = responses(DELAYED, THETA, f, CONTEXT, spread)[0]
    np.testing.assert_array_equal(model[spread == 0], exact[spread == 0])
    assert np.all(model[spread > 0] != exact[spread > 0])


def test_thinning_records_each_groups_spread_of_frequencies():
    from sysid.identification.etfe import etfe, thin_response

    rng = np.random.default_rng(2)
    fs = 1000.0
    force = rng.standard_normal((2, int(60 * fs)))
    fr = etfe(force, np.cumsum(force, axis=1) / fs, fs)
    thin = thin_response(fr, max_bins=500)
    edges = np.geomspace(fr.f_hz[0], fr.f_hz[-1], 501)
    group = np.clip(np.searchsorted(edges, fr.f_hz, side="right") - 1, 0, 499)
    expected = [np.std(fr.f_hz[group == g]) for g in np.unique(group)]
    np.testing.assert_allclose(thin.f_spread_hz, expected, rtol=1e-6, atol=1e-9)
    assert fr.f_spread_hz is None and thin_response(fr, max_bins=fr.f_hz.size) is fr
