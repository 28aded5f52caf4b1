"""The coupled master G_hat(s) = (M s^2 + B s + K)^-1 against closed forms."""

import numpy as np
import pytest

from sysid.coupled import CoupledModel
from sysid.errors import ParameterError


def test_diagonal_model_is_n_one_axis_models():
    """Uncoupled axes: each diagonal entry is 1/(m s^2 + b s + k), the off-diagonal ones zero."""
    m, b, k = np.array([0.1, 0.2]), np.array([2.0, 3.0]), np.array([2e4, 5e4])
    g = CoupledModel(np.diag(m), np.diag(b), np.diag(k))
    f = np.array([1.0, 50.0, 300.0])
    s = 2j * np.pi * f
    G = g.response(f)
    for i in range(2):
        np.testing.assert_allclose(G[:, i, i], 1 / (m[i] * s**2 + b[i] * s + k[i]), rtol=1e-12)
    np.testing.assert_array_equal(G[:, 0, 1], 0)
    modes = g.modes()
    np.testing.assert_allclose([md.frequency_hz for md in modes], np.sort(np.sqrt(k / m)) / (2 * np.pi), rtol=1e-12)
    zeta = b / (2 * np.sqrt(k * m))
    np.testing.assert_allclose([md.damping_ratio for md in modes], zeta[np.argsort(np.sqrt(k / m))], rtol=1e-12)


def test_proportional_damping_modes_are_the_undamped_eigenvectors():
    """B = a M + c K: the modes' shapes are the generalised eigenvectors of (K, M), their damping
    ratios a/(2 w) + c w/2 (Rayleigh damping, any vibration text)."""
    from scipy.linalg import eigh

    M = np.array([[0.2, 0.02], [0.02, 0.1]])
    K = np.array([[4e4, -1e4], [-1e4, 3e4]])
    a, c = 5.0, 2e-5
    g = CoupledModel(M, a * M + c * K, K)
    w2, phi = eigh(K, M)
    w = np.sqrt(w2)
    modes = g.modes()
    np.testing.assert_allclose([md.frequency_hz for md in modes], w / (2 * np.pi), rtol=1e-9)
    np.testing.assert_allclose([md.damping_ratio for md in modes], a / (2 * w) + c * w / 2, rtol=1e-9)
    for md, v in zip(modes, phi.T):
        v = v / np.linalg.norm(v) * np.sign(v[np.argmax(np.abs(v))])
        np.testing.assert_allclose(md.shape, v, atol=1e-9)


def test_state_space_response_equals_the_inverse():
    import warnings

    from scipy.signal import BadCoefficients, freqresp, ss2tf

    M = np.array([[0.2, 0.02], [0.02, 0.1]])
    g = CoupledModel(M, np.array([[3.0, -0.5], [-0.5, 2.0]]), np.array([[4e4, -1e4], [-1e4, 3e4]]))
    A, B, C, D = g.state_space()
    f = np.geomspace(1, 1000, 7)
    for j in range(2):
        num, den = ss2tf(A, B, C, D, input=j)
        for i in range(2):
            with warnings.catch_warnings():  # the numerator's leading zeros, which freqresp trims
                warnings.simplefilter("ignore", BadCoefficients)
                _, h = freqresp((num[i], den), w=2 * np.pi * f)
            np.testing.assert_allclose(h, g.response(f)[:, i, j], rtol=1e-8)


@pytest.mark.parametrize("bad", ["asymmetric", "indefinite", "shape"])
def test_refuses_matrices_that_are_not_a_master(bad):
    M, B, K = np.eye(2), np.eye(2), np.eye(2) * 100
    if bad == "asymmetric":
        K = np.array([[100.0, 1.0], [0.0, 100.0]])
    elif bad == "indefinite":
        B = np.diag([1.0, -1.0])
    else:
        M = np.eye(3)
    with pytest.raises(ParameterError):
        CoupledModel(M, B, K)
