"""The default band's mode (sysid.identification.band): a two-mass device's structural peak is
preferred over a more prominent hand mode, a small second mode above a single one is not, though it
too has an antiresonance below it (two modes of opposite phase summed)."""

import numpy as np
import pytest

from sysid.frequency_response import FrequencyResponse
from sysid.identification.band import dominant_mode
from sysid.identification.bins import usable_bins
from sysid.models import ReducedModel
from sysid.simulated_rig import second_mode
from sysid.testbed import DEFAULT_TESTBED


def _exact(response, f) -> FrequencyResponse:
    G = response(f)
    return FrequencyResponse(f_hz=f, response=G, magnitude=np.abs(G), phase=np.unwrap(np.angle(G)),
                             uncertainty=1e-3 * np.abs(G), coherence=np.full(f.size, 0.99), raw_response=G,
                             input_power=np.ones(f.size), n_trials=3, sample_rate_hz=10_000.0, record_samples=20_000)


F = 0.5 * np.arange(2, 9000)


@pytest.mark.parametrize("zeta2, zeta", [(0.01, 0.03), (0.05, 0.03), (0.02, 0.05)])
def test_a_small_second_mode_above_a_single_mode_is_not_the_dominant_one(zeta2, zeta):
    # issue 24's unmodelled dynamics: 3 times above the band's top (4 times the mode) at -30 dB there;
    # its peak in |G| w^2 is 0.19-0.59 of the device's, with an antiresonance below it (where a
    # lightly damped second mode's peak rises above a well damped device's, it is the dominant one)
    device = ReducedModel.from_resonance(0.05, 110.0, zeta)
    extra = second_mode(device, 12 * 110.0, zeta2, at_hz=4 * 110.0, level_db=-30.0)
    fr = _exact(lambda f: device.response(f) + extra.response(f), F)
    mode = dominant_mode(fr, usable_bins(fr))
    assert mode.frequency_hz == pytest.approx(110.0, rel=0.03) and not mode.structural, mode


def test_a_two_mass_devices_structural_peak_is_preferred_to_its_hand_mode():
    fr = _exact(DEFAULT_TESTBED.master_model().response, F)
    mode = dominant_mode(fr, usable_bins(fr))
    assert mode.frequency_hz == pytest.approx(72.0, rel=0.03) and mode.structural, mode
