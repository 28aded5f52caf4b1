"""The cancellation filter: the paper's Tustin map for a bare model, the exact sampled chain when
the model carries a delay or a drive pole."""

import numpy as np
import pytest

from sysid.cancellation.filter_design import discretize_reduced
from sysid.errors import ParameterError
from sysid.identification.sampled_models import cancellation_filter
from sysid.models import MeasurementChain, ReducedModel
from sysid.sampled import zoh_response

MODEL = ReducedModel(0.12, 5.4, 24_500.0)


def test_a_bare_model_gives_the_papers_tustin_filter():
    a = cancellation_filter(MODEL, 5000.0, prewarp_hz=70.0)
    b = discretize_reduced(MODEL, 5000.0, prewarp_hz=70.0)
    assert a.method == "tustin" and np.array_equal(a.b, b.b) and np.array_equal(a.a, b.a)


@pytest.mark.parametrize("chain", [MeasurementChain(delay_s=1.23e-3), MeasurementChain(drive_pole_hz=300.0),
                                   MeasurementChain(delay_s=2.5e-3, drive_pole_hz=300.0, highpass_hz=20.0)])
def test_a_chain_gives_the_exact_sampled_delayed_model_without_the_sensors_highpass(chain):
    filt = cancellation_filter(MODEL, 5000.0, chain=chain)
    f = np.geomspace(1.0, 2000.0, 60)
    num, den = MeasurementChain(delay_s=chain.delay_s, drive_pole_hz=chain.drive_pole_hz).apply(*MODEL.tf())
    np.testing.assert_allclose(filt.response(f), zoh_response(num, den, f, 5000.0, delay_s=chain.delay_s),
                               rtol=1e-9)
    assert filt.method == "zoh" and np.all(np.abs(filt.poles()) < 1)


def test_the_delay_can_be_left_out_and_prewarp_is_refused_with_a_chain():
    chain = MeasurementChain(delay_s=1e-3, drive_pole_hz=300.0)
    without = cancellation_filter(MODEL, 5000.0, chain=chain, include_delay=False)
    assert without.b[1] != 0.0  # no whole-sample zeros beyond the hold's one
    with pytest.raises(ParameterError, match="prewarp_hz applies to the Tustin filter"):
        cancellation_filter(MODEL, 5000.0, chain=chain, prewarp_hz=70.0)
