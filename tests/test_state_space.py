"""The N-axis sampled-data primitive against scipy and the one-axis toolbox: the exact ZOH of a multi-input
system with per-input delays, its response, its run in double and single precision."""

import numpy as np
import pytest
from scipy.signal import cont2discrete, dlsim, ss2tf

from sysid.errors import ParameterError
from sysid.sampled import zoh_filter, zoh_response
from sysid.state_space import (
    DiscreteStateSpace,
    StateSpaceFilter,
    delayed_zoh,
    diagonal_system,
    drive_augmented,
    lsim_float32,
    ss_float32_deviation,
    ss_response,
)
from tests.conftest import chain_of

FS = 5000.0
F = np.array([0.0, 0.7, 3.0, 31.0, 71.5, 140.0, 900.0, 2400.0])


def two_axis():
    """A coupled 2-mass, 2-input system (the motors of a small coupled master), its (A, B, C)."""
    M = np.diag([0.12, 0.10])
    B = np.array([[2.0, -0.4], [-0.4, 1.5]])
    K = np.array([[18000.0, -3000.0], [-3000.0, 15000.0]])
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ B]])
    return A, np.vstack([np.zeros((2, 2)), Mi]), np.hstack([np.eye(2), np.zeros((2, 2))])


def test_without_delay_it_is_scipys_zoh():
    A, B, C = two_axis()
    Ad, Bd, _, _, _ = cont2discrete((A, B, C, np.zeros((2, 2))), 1 / FS, method="zoh")
    sys = delayed_zoh(A, B, C, FS, [0.0, 0.0])
    # Both are one matrix exponential of the same augmented matrix: equal to its rounding.
    np.testing.assert_allclose(sys.A, Ad, rtol=0, atol=1e-14)
    np.testing.assert_allclose(sys.B, Bd, rtol=0, atol=1e-14 * np.abs(Bd).max())


@pytest.mark.parametrize("delay_s, pole_hz", [(0.0, None), (3 / FS, None), (0.00123, None), (0.00123, 400.0),
                                             (0.0002, 250.0)])
def test_one_input_is_the_one_axis_zoh_filter(rng, delay_s, pole_hz):
    """For one axis the primitive is sysid.sampled's modified z-transform (zoh_response) and filter
    (zoh_filter): the loop's N-axis plant and the one-axis cancellation filter are one discretisation."""
    m, b, k = 0.2, 3.0, 4e4
    chain = chain_of(delay_s=delay_s, drive_pole_hz=pole_hz)
    A = np.array([[0.0, 1.0], [-k / m, -b / m]])
    Aa, Ba = drive_augmented(A, np.array([[0.0], [1 / m]]), [chain.drive_tf()])
    Ca = np.zeros((1, Aa.shape[0]))
    Ca[0, 0] = 1.0
    sys = delayed_zoh(Aa, Ba, Ca, FS, [delay_s])
    num, den = chain.apply([1.0], [m, b, k], sensor=False)
    # Two exact routes (residues and a Vandermonde solve against matrix exponentials): they agree to a
    # few hundred ulps of the lightly damped mode's conditioning.
    np.testing.assert_allclose(sys.response(F)[:, 0, 0], zoh_response(num, den, F, FS, delay_s=delay_s), rtol=1e-10)
    u = rng.standard_normal(3000)
    y = StateSpaceFilter(sys).lsim(u[:, None])[:, 0]
    ref = zoh_filter(num, den, FS, delay_s=delay_s).lfilter(u)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-11 * np.abs(ref).max())


def test_each_input_has_its_own_delay():
    """Column j is the modified z-transform of G_ij(s) with input j's delay (Franklin, Powell & Workman,
    Sec. 4.4.5), entry by entry from scipy's ss2tf."""
    A, B, C = two_axis()
    delays = [0.00123, 0.0004]
    H = delayed_zoh(A, B, C, FS, delays).response(F)
    for j, tau in enumerate(delays):
        num, den = ss2tf(A, B, C, np.zeros((2, 2)), input=j)
        for i in range(2):
            ref = zoh_response(np.trim_zeros(num[i], "f"), den, F, FS, delay_s=tau)
            np.testing.assert_allclose(H[:, i, j], ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def test_the_run_is_dlsims_recursion(rng):
    A, B, C = two_axis()
    sys = delayed_zoh(A, B, C, FS, [0.00123, 0.0])
    u = rng.standard_normal((500, 2))
    _, ref, _ = dlsim((sys.A, sys.B, sys.C, sys.D, 1 / FS), u)
    got = StateSpaceFilter(sys).lsim(u)
    np.testing.assert_array_equal(got, ref)  # the same products in the same order
    filt = StateSpaceFilter(sys)
    stepped = np.array([filt.step(row) for row in u])
    np.testing.assert_array_equal(stepped, ref)


def test_the_response_of_a_pure_delay_line():
    """A shift register is defective (every eigenvalue 0): its response is z^-d exactly."""
    d = 7
    A = np.diag(np.ones(d - 1), -1)
    B = np.zeros((d, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, d))
    C[0, -1] = 1.0
    H = ss_response(A, B, C, np.zeros((1, 1)), F, FS)[:, 0, 0]
    np.testing.assert_allclose(H, np.exp(-2j * np.pi * F / FS * d), rtol=0, atol=1e-13)


def test_the_diagonal_keeps_each_axis_and_drops_the_coupling():
    A, B, C = two_axis()
    sys = delayed_zoh(A, B, C, FS, [0.00123, 0.0])
    H, Hd = sys.response(F), diagonal_system(sys).response(F)
    np.testing.assert_allclose(Hd[:, [0, 1], [0, 1]], H[:, [0, 1], [0, 1]], rtol=1e-12)
    assert np.all(Hd[:, 0, 1] == 0) and np.all(Hd[:, 1, 0] == 0)


def test_float_run_is_close_to_double_and_an_unstable_filter_is_refused():
    A, B, C = two_axis()
    sys = delayed_zoh(A, B, C, FS, [0.00123, 0.0])
    worst, rel = ss_float32_deviation(sys, n_samples=3000)
    # float32 has 6e-8 of relative precision; the mode's gain of ~30 over a few hundred ticks of memory
    # amplifies rounding by 1e2, not by more.
    assert 0 < rel < 1e-5, rel
    y = lsim_float32(sys, np.ones((10, 2)))
    assert y.dtype == np.float32 and y[0].tolist() == [0.0, 0.0]  # read before the first force acts
    with pytest.raises(ParameterError, match="outside the unit circle"):
        StateSpaceFilter(DiscreteStateSpace([[1.0]], [[1.0]], [[1.0]], [[0.0]], FS))
    with pytest.raises(ParameterError, match="delays for"):
        delayed_zoh(A, B, C, FS, [0.0])
