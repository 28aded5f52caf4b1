"""The measurement chain's sensor low-pass against scipy's analog Butterworth design."""

import numpy as np
import pytest
from scipy.signal import butter, freqs

from sysid.errors import ParameterError
from sysid.models import MeasurementChain, ReducedModel

MODEL = ReducedModel(0.12, 5.4, 24_500.0)
F_HZ = np.geomspace(1.0, 3000.0, 80)


@pytest.mark.parametrize("order", [1, 2])
def test_the_sensor_lowpass_is_the_butterworth_on_the_sensor_side_only(order):
    chain = MeasurementChain(delay_s=1e-3, drive_pole_hz=400.0, highpass_hz=20.0, highpass_order=2,
                             lowpass_hz=300.0, lowpass_order=order)
    w = 2 * np.pi * F_HZ
    s = 1j * w
    # reference: scipy.signal.butter(order, 2 pi 300, analog=True), an independent design
    _, L = freqs(*butter(order, 2 * np.pi * 300.0, analog=True), worN=w)
    _, S = freqs(*butter(2, 2 * np.pi * 20.0, "highpass", analog=True), worN=w)
    D = 1.0 / (1.0 + s / (2 * np.pi * 400.0))
    num, den = chain.apply(*MODEL.tf())
    # rtol: polynomial products of coefficients spanning ~1e12, evaluated in double precision
    np.testing.assert_allclose(np.polyval(num, s) / np.polyval(den, s), MODEL.at(s) * D * S * L, rtol=1e-9)
    num, den = chain.apply(*MODEL.tf(), sensor=False)  # the cancellation filter's part
    np.testing.assert_allclose(np.polyval(num, s) / np.polyval(den, s), MODEL.at(s) * D, rtol=1e-12)
    (hn, hd), (ln_, ld_) = chain.highpass_tf(), chain.lowpass_tf()
    np.testing.assert_allclose(np.polyval(hn, s) / np.polyval(hd, s) * np.polyval(ln_, s) / np.polyval(ld_, s), S * L,
                               rtol=1e-9)
    # -3 dB at the corner, whatever the order
    ln, ld = chain.lowpass_tf()
    corner = 2j * np.pi * 300.0
    assert abs(np.polyval(ln, corner) / np.polyval(ld, corner)) == pytest.approx(1 / np.sqrt(2), rel=1e-12)
    assert chain.has_sensor_dynamics and not MeasurementChain(delay_s=1e-3).has_sensor_dynamics
    from sysid.io.model_file import chain_dict

    assert chain_dict(chain)["sensor_lowpass"] == {"hz": 300.0, "order": order}
    assert chain_dict(MeasurementChain())["sensor_lowpass"] is None


def test_a_chain_without_lowpass_applies_exactly_as_before():
    # the same np.convolve products, bit for bit (the goldens rely on it)
    chain = MeasurementChain(drive_pole_hz=400.0, highpass_hz=0.5, highpass_order=1)
    num, den = chain.apply(*MODEL.tf())
    assert np.array_equal(num, np.convolve([1.0], [1.0, 0.0]))
    assert np.array_equal(den, np.convolve(np.convolve(MODEL.tf()[1], chain.drive_tf()[1]), [1.0, 2 * np.pi * 0.5]))


@pytest.mark.parametrize("kwargs, message", [
    ({"lowpass_hz": 0.0}, "lowpass_hz"), ({"lowpass_hz": 300.0, "lowpass_order": 3}, "lowpass_order"),
])
def test_a_bad_lowpass_is_refused(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        MeasurementChain(**kwargs)
