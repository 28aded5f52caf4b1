"""The N x N response: the sampled model against independent references, the estimate against the exact
sampled model on noise-free simulations of both excitations, and the estimator's refusals."""

import numpy as np
import pytest

from sysid.coupled import CoupledModel
from sysid.errors import InputError
from sysid.identification.excitation import MultisineDesign, SweepDesign, multisine, swept_sine
from sysid.multiaxis.coupled_fit import AxisChains, sampled_response
from sysid.multiaxis.excitation import for_axes
from sysid.multiaxis.mimo_response import matrix_response
from sysid.sampled import ss_zoh_response, zoh_response
from tests.identification.coupled_devices import Device, simulate

FS = 5000.0
NO_NOISE = {"force_resolution": 0.0, "actuator_noise": 0.0, "encoder_resolution": 0.0}

# Three coupled axes, modes at 52, 74 and 105 Hz damped at 0.1 to 0.13: the slowest decays as
# e^{-t/tau} with tau = 1/(zeta w) = 31 ms, so after a 0.4 s period a transient is e^-13 = 2e-6 of itself.
DAMPED = CoupledModel(np.diag([0.12, 0.15, 0.1]),
                      [[12.0, -2.0, 0.5], [-2.0, 15.0, -1.0], [0.5, -1.0, 14.0]],
                      [[2.4e4, -6e3, 2e3], [-6e3, 3.0e4, -4e3], [2e3, -4e3, 3.5e4]])
DELAYS = (0.2e-3, 0.45e-3, 0.05e-3)  # fractions of the 0.2 ms period: the modified z-transform's case


def test_damped_device_is_what_the_comment_says():
    modes = DAMPED.modes()
    assert min(m.damping_ratio * 2 * np.pi * m.frequency_hz for m in modes) * 0.4 > 12


def test_sampled_response_without_delay_is_the_zoh_state_space():
    f = np.linspace(1.0, 2000.0, 300)
    g = sampled_response(DAMPED, f, FS)
    ref = ss_zoh_response(*DAMPED.state_space(), f, FS)
    np.testing.assert_allclose(g, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())  # two exact routes, rounding


def test_the_residue_form_is_the_delayed_zoh_systems_response():
    """sysid.coupled.coupled_zoh_response (the fit's) against sysid.state_space.delayed_zoh (the filter's
    and the loop's): one sampled model, two forms; fractional delays per input of 1, 2.25 and 0.25 periods."""
    from sysid.state_space import delayed_zoh

    f = np.linspace(1.0, 2400.0, 300)
    A, B, C, _ = DAMPED.state_space()
    ref = delayed_zoh(A, B, C, FS, DELAYS).response(f)
    np.testing.assert_allclose(DAMPED.sampled_response(f, FS, delays_s=DELAYS), ref, rtol=1e-9,
                               atol=1e-12 * np.abs(ref).max())  # two exact forms: rounding


@pytest.mark.parametrize(("kind", "order"), [("position", 0), ("velocity", 1), ("acceleration", 2)])
def test_one_axis_with_a_fractional_delay_is_the_modified_z_transform(kind, order):
    """N = 1 against sysid.sampled.zoh_response, an independent implementation of the same sampling."""
    m, b, k = 0.12, 3.0, 2.4e4
    one = CoupledModel([[m]], [[b]], [[k]])
    f = np.linspace(1.0, 2400.0, 400)
    tau = 0.37e-3  # 1.85 periods
    g = sampled_response(one, f, FS, AxisChains((tau,), (1,)), output_kind=kind)[:, 0, 0]
    ref = zoh_response([1.0], [m, b, k], f, FS, delay_s=tau, output_order=order)
    np.testing.assert_allclose(g, ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())  # rounding of two exact forms


def _noise_free(force, kind="position"):
    return simulate(Device(DAMPED, delays_s=DELAYS), force, FS, noise=NO_NOISE, output=kind)


@pytest.mark.parametrize("kind", ["position", "velocity"])
def test_segments_of_a_sweep_give_the_exact_sampled_response(kind):
    exc = for_axes(swept_sine(SweepDesign(f_start_hz=300.0, f_stop_hz=5.0, duration_s=1.0, tail_s=0.6)), 3)
    x = _noise_free(exc.force_n, kind=kind)
    mr = matrix_response([exc.force_n, exc.force_n], [x, x], FS, output_kind=kind, smooth=1)
    assert mr.layout == "segments" and mr.n_records == 2 and mr.n_axes == 3
    true = sampled_response(DAMPED, mr.f_hz, FS, AxisChains(DELAYS, (1, 1, 1)), output_kind=kind)
    # each segment starts and ends at rest (the tail: e^{-0.6 s / 31 ms} = 4e-9), so its DFT is the
    # exact product G U; what remains is rounding
    np.testing.assert_allclose(mr.raw_response, true, rtol=1e-7, atol=1e-9 * np.abs(true).max())


def test_hadamard_multisine_gives_the_exact_sampled_response():
    exc = for_axes(multisine(MultisineDesign(f_lo_hz=5.0, f_hi_hz=300.0, duration_s=1.6, periods=4)), 3)
    x = _noise_free(exc.force_n)
    mr = matrix_response([exc.force_n], [x], FS)
    assert mr.layout == "periodic" and mr.smooth_bins == 1  # a periodic log is not smoothed by default
    assert mr.n_records == 3  # the 2nd, 3rd and 4th period of every sign pattern
    true = sampled_response(DAMPED, mr.f_hz, FS, AxisChains(DELAYS, (1, 1, 1)))
    # steady state after one period: the transient of a sign change is e^-13 of itself
    np.testing.assert_allclose(mr.raw_response, true, rtol=1e-5, atol=1e-5 * np.abs(true).max())
    np.testing.assert_allclose(mr.coherence, 1.0, atol=1e-9)  # noise-free: the forces explain all the motion


def test_noise_lowers_the_coherence_and_the_uncertainty_covers_the_error(rng):
    exc = for_axes(multisine(MultisineDesign(f_lo_hz=5.0, f_hi_hz=300.0, duration_s=1.6, periods=4)), 3)
    dev = Device(DAMPED, delays_s=DELAYS)
    x = [simulate(dev, exc.force_n, FS, rng=rng) for _ in range(2)]
    mr = matrix_response([exc.force_n] * 2, x, FS)
    true = sampled_response(DAMPED, mr.f_hz, FS, AxisChains(DELAYS, (1, 1, 1)))
    assert 0.5 < np.median(mr.coherence) < 1.0
    z = np.abs(mr.raw_response - true) / mr.uncertainty
    assert np.mean(z < 3.0) >= 0.95  # a 1-sigma that deserves the name: 3 sigma covers 95 % of the entries


def test_a_force_on_every_axis_at_once_that_repeats_nothing_is_refused(rng):
    force = rng.standard_normal((4000, 3))
    with pytest.raises(InputError, match="cannot be separated"):
        matrix_response([force], [force], FS)


def test_an_axis_never_excited_is_refused():
    exc = for_axes(swept_sine(SweepDesign(duration_s=0.5, tail_s=0.2)), 3)
    force = exc.force_n.copy()
    force[:, 1] = 0.0
    with pytest.raises(InputError, match="axis 2 has no force"):
        matrix_response([force], [force], FS)
