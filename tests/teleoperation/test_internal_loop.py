"""The discrete internal-loop analysis against independent constructions and analytic limits."""

import numpy as np
import pytest
from scipy.signal import cont2discrete, freqz, ss2tf

from sysid.sampled import filter_response, ss_zoh_response
from sysid.teleoperation.compensators import Compensation
from sysid.teleoperation.internal_loop import (
    default_grid,
    lambda_max,
    lambda_max_from_response,
    margins,
    master_zoh_response,
    slave_contact_response,
)
from sysid.testbed import DEFAULT_TESTBED

FS = 5000.0
F = np.geomspace(0.5, 2400, 400)


def test_zoh_response_matches_scipy_discretisation():
    """Against scipy's ZOH matrices, C (zI - Ad)^-1 Bd solved directly at each frequency."""
    m = DEFAULT_TESTBED.master_model()
    A, B, C, D = m.state_space()
    Ad, Bd, Cd, _, _ = cont2discrete((A, B[:, :1], C, D[:, :1]), 1 / FS, method="zoh")
    z = np.exp(2j * np.pi * F / FS)
    h = np.array([(Cd @ np.linalg.solve(zk * np.eye(4) - Ad, Bd))[0, 0] for zk in z])
    np.testing.assert_allclose(master_zoh_response(m, F, FS), h, rtol=1e-9)


def test_zoh_response_tends_to_continuous_well_below_nyquist():
    m = DEFAULT_TESTBED.master_model()
    f = np.array([1.0, 5.0, 20.0])
    # ZOH adds a half-sample delay and a sinc; at f << fs they vanish: error ~ pi f / fs.
    np.testing.assert_allclose(master_zoh_response(m, f, FS), m.response(f), rtol=3 * np.pi * 20 / FS)


def test_filter_response_matches_freqz(rng):
    b, a = rng.standard_normal(3), np.r_[1.0, -0.5, 0.06]
    _, h = freqz(b, a, worN=F, fs=FS)
    np.testing.assert_allclose(filter_response(b, a, F, FS), h, rtol=1e-12)


def test_slave_contact_response_against_polynomial_algebra():
    """Build Gs = z^-d K PF / (1 + z^-d K Px) as one rational function in z^-1 from scipy's ZOH
    discretisation and compare with the frequency-domain composition."""
    tb = DEFAULT_TESTBED
    s, e, d = tb.slave, tb.environment, tb.loop.delay_samples
    A = np.array([[0.0, 1.0], [-e.stiffness / s.mass, -e.damping / s.mass]])
    B = np.array([[0.0], [1.0 / s.mass]])
    C = np.array([[1.0, 0.0], [e.stiffness, e.damping]])
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, np.zeros((2, 1))), 1 / FS, method="zoh")
    num, den = ss2tf(Ad, Bd, Cd, Dd)  # equal degrees, so these are also coefficients of z^-k
    nx, nf = num[0], num[1]
    dK = np.convolve(np.r_[np.zeros(d), 1.0], [s.kp + s.kd * FS, -s.kd * FS])  # z^-d K(z)
    top = np.convolve(dK, nf)
    bottom = np.convolve(dK, nx)
    bottom[: den.size] += den
    h = filter_response(top, bottom, F, FS)
    np.testing.assert_allclose(slave_contact_response(s, e, tb.loop, F), h, rtol=1e-6)


def test_lambda_max_of_first_order_loop_is_analytic():
    """L1 = k z^-1 / (1 - a z^-1): closed-loop pole z = a - lam k leaves the unit circle at
    lam = (1 + a)/k, the locus crossing -1/lam at Nyquist (z = -1)."""
    k, a = 0.2, 0.6
    f = np.linspace(0, FS / 2, 2001)
    L1 = filter_response([0.0, k], [1.0, -a], f, FS)
    lim = lambda_max_from_response(f, L1)
    assert lim.lambda_max == pytest.approx((1 + a) / k, rel=1e-9)
    assert lim.frequency_hz == pytest.approx(FS / 2)


def test_lambda_max_of_delayed_integrator_loop_is_analytic():
    """L1 = g z^-2/(1 - z^-1) (integrator with one extra delay): characteristic z^2 - z + lam g = 0
    has complex poles of modulus sqrt(lam g): unstable for lam > 1/g, crossing at z = exp(+-j pi/3),
    i.e. f = fs/6."""
    g = 0.05
    f = np.geomspace(1.0, FS / 2, 20001)
    lim = lambda_max_from_response(f, filter_response([0.0, 0.0, g], [1.0, -1.0], f, FS))
    assert lim.lambda_max == pytest.approx(1 / g, rel=1e-6)
    assert lim.frequency_hz == pytest.approx(FS / 6, rel=1e-4)


def test_ss_zoh_response_shape():
    A = np.array([[-1.0]])
    H = ss_zoh_response(A, np.ones((1, 2)), np.ones((3, 1)), np.zeros((3, 2)), [1.0, 2.0], FS)
    assert H.shape == (2, 3, 2)


def test_margins_of_discrete_integrator():
    """L = g z^-1/(1 - z^-1) = e^{-j w/2} / (2 j sin(w/2)) per unit lam: unity gain where
    2 sin(w_c/2) = lam g, phase -90 - w_c/2, so the phase margin is 90 deg - w_c/2; the locus crosses
    the negative real axis at Nyquist, |L| = g/2, so lambda_max = 2/g."""
    g, lam = 0.1, 3.0
    f = np.geomspace(0.1, FS / 2, 50001)
    L1 = filter_response([0.0, g], [1.0, -1.0], f, FS)
    m = margins(f, L1, lam)
    wc = 2 * np.arcsin(lam * g / 2)
    assert m.crossover_hz == pytest.approx(wc * FS / (2 * np.pi), rel=1e-4)
    assert m.phase_margin_deg == pytest.approx(90 - np.degrees(wc) / 2, abs=1e-3)
    assert m.gain_margin == pytest.approx((2 / g) / lam, rel=1e-6)


def test_lambda_max_finds_a_static_positive_feedback_at_dc():
    """L1 = -g (1 - a) z^-1 / (1 - a z^-1) (a low-pass fed back with the wrong sign): the closed-loop
    pole z = a + lam g (1 - a) leaves the unit circle at z = +1 when lam = 1/g, where L1(1) = -g. The
    locus never crosses the negative real axis at any w > 0, so only the DC point can show it."""
    g, a = 0.25, 0.9
    f = default_grid(FS, n=3000)
    assert f[0] == 0.0 and f[-1] == FS / 2
    lim = lambda_max_from_response(f, filter_response([0.0, -g * (1 - a)], [1.0, -a], f, FS))
    assert lim.lambda_max == pytest.approx(1 / g, rel=1e-12)
    assert lim.frequency_hz == 0.0
    # With the right sign the pole z = a - lam g (1 - a) leaves at z = -1 instead, at (1 + a)/(g (1 - a)).
    right = lambda_max_from_response(f, filter_response([0.0, g * (1 - a)], [1.0, -a], f, FS))
    assert right.lambda_max == pytest.approx((1 + a) / (g * (1 - a)), rel=1e-9)
    assert right.frequency_hz == pytest.approx(FS / 2)


def test_cancelling_a_softer_hand_than_the_users_is_a_static_instability():
    """A cancellation filter that models the hand softer than it is over-predicts the master's static
    compliance: L1(1) = mu (Gf(0) - Ghat(0)) Gs(0) < 0 with Gf(0) = 1/ku + 1/km and
    Gs(0) = ke kp / (ke + kp) (the PD-servoed slave on the wall at rest), so lambda_max = -1/L1(1)."""
    from dataclasses import replace

    from sysid.cancellation.filter_design import tustin_ba

    tb = DEFAULT_TESTBED
    true = tb.master_model()
    soft = replace(true, user_stiffness=true.user_stiffness / 2)
    lim = lambda_max(true, tb, compensation=Compensation(cancel_ba=tustin_ba(soft, tb.loop.rate_hz)))
    ku, km = true.user_stiffness, true.transmission_stiffness
    kp, ke = tb.slave.kp, tb.environment.stiffness
    L0 = ((1 / ku + 1 / km) - (2 / ku + 1 / km)) * ke * kp / (ke + kp)
    assert lim.frequency_hz == 0.0
    assert lim.lambda_max == pytest.approx(-1 / L0, rel=1e-6)


def test_the_contact_loop_sees_the_master_through_the_testbeds_drive_chain():
    from dataclasses import replace

    from sysid.chain import Chain, Delay, DrivePole
    from sysid.sampled import zoh_response
    from sysid.teleoperation.internal_loop import contact_loop_response
    from sysid.testbed import DriveParams, SensorParams

    tb = replace(DEFAULT_TESTBED, drive=DriveParams(pole_hz=400.0), sensor=SensorParams(latency_s=0.00123))
    m = tb.master_model()
    chain = Chain((DrivePole(400.0), Delay(0.00123)))
    assert tb.drive_chain() == chain
    Gf = zoh_response(*chain.tf(m, sensor=False), F, FS, delay_s=0.00123)
    # rtol: the chain's own poles against np.roots of their expanded product (the 3 Hz hand mode's
    # pair within 4e-3 of z = 1 carries the roots' rounding; measured 1e-10)
    np.testing.assert_allclose(master_zoh_response(m, F, FS, chain=chain), Gf, rtol=1e-9)
    # L1 is linear in Gf (standard controller): the chained loop over the bare one is Gf_chain / Gf.
    ratio = contact_loop_response(m, tb, F) / contact_loop_response(m, DEFAULT_TESTBED, F)
    np.testing.assert_allclose(ratio, Gf / master_zoh_response(m, F, FS), rtol=1e-9)


def test_a_latency_or_a_drive_pole_lowers_the_standard_controllers_limit():
    from dataclasses import replace

    from sysid.testbed import DriveParams, SensorParams

    def limit(latency_s=0.0, pole_hz=None):
        tb = replace(DEFAULT_TESTBED, sensor=SensorParams(latency_s=latency_s), drive=DriveParams(pole_hz=pole_hz))
        return lambda_max(tb.master_model(), tb).lambda_max

    # More phase lag at the structural mode, where the locus crosses the negative real axis, brings
    # the crossing closer to -1/lam: the limit falls with every added lag.
    by_latency = [limit(t) for t in (0.0, 0.1e-3, 0.3e-3, 0.6e-3)]
    assert all(a > b for a, b in zip(by_latency, by_latency[1:], strict=False)), by_latency
    by_pole = [limit(0.0, p) for p in (None, 2000.0, 800.0, 400.0)]
    assert all(a > b for a, b in zip(by_pole, by_pole[1:], strict=False)), by_pole
    assert limit(0.6e-3, 400.0) < min(by_latency[-1], by_pole[-1])
