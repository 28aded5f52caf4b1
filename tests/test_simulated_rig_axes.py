"""The N-axis recorder plays the exact sampled master: a periodic force's steady-state response is the
ZOH frequency response of the coupled device, entry by entry."""

import numpy as np

from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
from sysid.sampled import ss_zoh_response
from sysid.simulated_rig import simulate_axes_master

FS = 5000.0


def test_a_periodic_force_on_one_axis_moves_every_axis_by_the_column_of_g(rng):
    tb = BUNDLED_COUPLED_TESTBEDS["3-axis-strong"].ideal()
    period, periods, bins = 5000, 4, np.arange(1, 301)  # 1 s periods, every 1 Hz to 300 Hz
    spectrum = np.zeros(period // 2 + 1, dtype=complex)
    spectrum[bins] = np.exp(2j * np.pi * rng.random(bins.size))
    one = np.fft.irfft(spectrum, period)
    A, B, C, D = tb.master_model().state_space()
    n = tb.n_axes
    G = ss_zoh_response(A, B[:, :n], C[:n], D[:n, :n], bins * FS / period, FS)
    for j in range(n):
        force = np.zeros((period * periods, n))
        force[:, j] = np.tile(one / np.abs(one).max(), periods)
        x = simulate_axes_master(tb, force, FS)
        last = slice((periods - 1) * period, periods * period)  # the modes have decayed by e^-20 by then
        H = np.fft.rfft(x[last], axis=0)[bins] / np.fft.rfft(force[last, j])[bins][:, None]
        np.testing.assert_allclose(H, G[:, :, j], rtol=1e-6, atol=1e-9 * np.abs(G).max())
