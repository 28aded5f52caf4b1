"""Tustin discretisation of the cancellation model and the pole check (sysid.sampled)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import bilinear

from sysid.cancellation.filter_design import discretize_reduced
from sysid.errors import InputError, ParameterError
from sysid.models import ReducedModel
from sysid.sampled import POLE_RADIUS_LIMIT, check_stable, tustin
from sysid.testbed import DEFAULT_TESTBED

FS = 5000.0


def paper_reduced() -> ReducedModel:
    """Motor mass on a spring tuned to the testbed's structural mode, lightly damped (zeta = 0.05)."""
    full = DEFAULT_TESTBED.master_model()
    m = full.motor_mass
    k = m * (2 * np.pi * full.resonances_hz()[-1]) ** 2
    return ReducedModel(mass=m, damping=2 * 0.05 * np.sqrt(k * m), stiffness=k)


def test_without_prewarp_equals_scipy_bilinear():
    red = paper_reduced()
    tf = discretize_reduced(red, FS)
    b_ref, a_ref = bilinear(*red.tf(), fs=FS)
    # bilinear already normalises a[0] = 1; the only difference allowed is b's zero padding.
    np.testing.assert_array_equal(tf.a, a_ref)
    np.testing.assert_array_equal(tf.b, np.concatenate([b_ref, np.zeros(3 - len(b_ref))]))
    assert tf.a[0] == 1.0 and len(tf.b) == len(tf.a) == 3
    assert tf.prewarp_hz is None and tf.method == "tustin"


@pytest.mark.parametrize("prewarp_hz", [10.0, 72.0, 400.0, 2000.0])
def test_prewarp_matches_continuous_response_at_prewarp_frequency(prewarp_hz):
    # python-control's test_sample_system_prewarp: H_d(e^{j w0 T}) = H(j w0).
    red = paper_reduced()
    tf = discretize_reduced(red, FS, prewarp_hz=prewarp_hz)
    Hd = tf.response([prewarp_hz])[0]
    Hc = red.response(prewarp_hz)
    # Exact in exact arithmetic; 1e-9 relative covers the rounding of tan() and of the coefficients
    # near the lightly damped resonance (condition number ~ 1/zeta^2 ~ 400).
    np.testing.assert_allclose(Hd, Hc, rtol=1e-9)


def test_prewarp_changes_the_filter_and_plain_tustin_is_off_at_high_frequency():
    # Guards the test above against a prewarp that does nothing: at 2 kHz plain Tustin is warped.
    red = paper_reduced()
    f = 2000.0
    plain = discretize_reduced(red, FS).response([f])[0]
    assert abs(plain / red.response(f) - 1) > 0.1


@pytest.mark.parametrize("prewarp_hz", [0.0, -5.0, FS / 2, FS, float("inf"), float("nan")])
def test_prewarp_outside_zero_to_nyquist_is_refused(prewarp_hz):
    with pytest.raises(ParameterError) as exc:
        discretize_reduced(paper_reduced(), FS, prewarp_hz=prewarp_hz)
    msg = str(exc.value)
    assert msg.startswith(f"prewarp_hz = {prewarp_hz!r} ")
    if FS / 2 <= prewarp_hz < float("inf"):
        assert "must be below Nyquist (2500 Hz" in msg


@pytest.mark.parametrize("field", ["mass", "damping", "stiffness"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_non_positive_parameters_are_refused(field, value):
    params = paper_reduced().parameters()
    params[field] = value
    with pytest.raises(ParameterError, match=field):
        discretize_reduced(ReducedModel(**params), FS)


@pytest.mark.parametrize("fs", [0.0, -1.0, float("inf")])
def test_bad_rate_is_refused(fs):
    with pytest.raises(ParameterError, match=r"fs_hz = .* must be positive|is not finite"):
        discretize_reduced(paper_reduced(), fs)


def test_pole_check_refuses_unstable_and_marginal_filters():
    # A resonator with poles at radius 1.01 (outside), and an integrator (pole exactly at z = 1).
    r, th = 1.01, 0.1
    a_unstable = [1.0, -2 * r * np.cos(th), r**2]
    with pytest.raises(ParameterError, match=r"outside the unit circle"):
        check_stable([1.0, 0.0, 0.0], a_unstable)
    with pytest.raises(ParameterError, match=r"on or outside"):
        check_stable([1.0, 0.0], [1.0, -1.0])
    with pytest.raises(InputError):
        check_stable([1.0, 0.0], [1.0, -1.0], error=InputError)
    with pytest.raises(ParameterError, match="a\\[0\\] = 0"):
        check_stable([1.0], [0.0, 1.0])


def test_pole_check_accepts_a_stable_filter_and_returns_its_poles():
    r, th = 0.99, 0.1
    poles = check_stable([1.0, 0.0, 0.0], [1.0, -2 * r * np.cos(th), r**2])
    np.testing.assert_allclose(sorted(np.abs(poles)), [r, r], rtol=1e-12)  # rounding of roots only
    assert POLE_RADIUS_LIMIT < 1


def test_tustin_maps_stable_continuous_poles_inside_and_keeps_dc_gain():
    red = paper_reduced()
    b, a = tustin(*red.tf(), FS)
    assert np.all(np.abs(np.roots(a)) < 1)
    # Tustin maps s = 0 to z = 1: the static gain 1/k is kept (to rounding).
    np.testing.assert_allclose(np.sum(b) / np.sum(a), 1 / red.stiffness, rtol=1e-9)
    # ... and s = infinity to z = -1: the response at Nyquist is 1/(m (2 fs)^2 ...) -> finite, and
    # for a strictly proper model the discrete filter has a zero at z = -1 (b(-1) = 0).
    np.testing.assert_allclose(np.polyval(b[::-1], -1.0), 0.0, atol=1e-12 * np.abs(b).max())




@settings(max_examples=60, deadline=None)
@given(
    mass=st.floats(1e-3, 100.0),
    f0_hz=st.floats(1.0, 1000.0),
    zeta=st.floats(1e-3, 2.0),
    fs_hz=st.sampled_from([1000.0, 2000.0, 5000.0, 10000.0, 40000.0]),
    warp_fraction=st.floats(0.001, 0.9),
)
def test_any_physical_reduced_model_gives_a_stable_filter_exact_at_the_prewarp(mass, f0_hz, zeta, fs_hz, warp_fraction):
    # Tustin maps the open left half-plane into the unit disc, so every positive (m, b, k) gives a
    # stable filter; prewarped at f_w it is exact there (python-control's test_sample_system_prewarp).
    k = mass * (2 * np.pi * f0_hz) ** 2
    red = ReducedModel(mass=mass, damping=2 * zeta * np.sqrt(k * mass), stiffness=k)
    f_w = warp_fraction * fs_hz / 2
    try:
        tf = discretize_reduced(red, fs_hz, prewarp_hz=f_w)
    except ParameterError as exc:  # only a pole within 1e-9 of the circle may be refused
        assert "unit circle" in str(exc)
        assert zeta * 2 * np.pi * f0_hz / fs_hz < 1e-6
        return
    assert np.all(np.abs(tf.poles()) < 1)
    # Exact in exact arithmetic. Rounding each coefficient by eps changes b(z)/a(z) by at most
    # eps (sum|b|/|b(z)| + sum|a|/|a(z)|): the condition number, large when the prewarp sits on a
    # lightly damped resonance at a low f0/fs (|a(z)| ~ (1 - r) sin(w0 T)). 20 eps of it covers the
    # rounding of the bilinear map and of tan() as well.
    zi = np.exp(-2j * np.pi * f_w / fs_hz)
    b, a = np.array(tf.b), np.array(tf.a)
    cond = (np.abs(b).sum() / abs(np.polyval(b[::-1], zi)) + np.abs(a).sum() / abs(np.polyval(a[::-1], zi)))
    rtol = max(20 * np.finfo(float).eps * cond, 1e-13)
    np.testing.assert_allclose(tf.response([f_w])[0], red.response(f_w), rtol=rtol)


@pytest.mark.parametrize("prewarp_hz", [None, 72.0, 1500.0])
def test_tustin_response_is_the_filters_response_from_the_same_map(prewarp_hz):
    # tustin_response evaluates the map s = c (z - 1)/(z + 1) itself; filter_response evaluates the
    # coefficients tustin() made with the same c. They agree to the rounding of the coefficients,
    # amplified near the lightly damped mode (zeta 0.05: condition ~1/zeta^2 = 400).
    from sysid.sampled import filter_response, tustin_response

    red = paper_reduced()
    f = np.geomspace(0.5, FS / 2 * 0.99, 400)
    direct = tustin_response(*red.tf(), f, FS, prewarp_hz=prewarp_hz)
    via_ba = filter_response(*tustin(*red.tf(), FS, prewarp_hz=prewarp_hz), f, FS)
    np.testing.assert_allclose(direct, via_ba, rtol=1e-10)


@pytest.mark.parametrize("prewarp_hz", [10.0, 72.0, 400.0, 2000.0])
def test_tustin_response_at_the_prewarp_frequency_is_the_continuous_response(prewarp_hz):
    # python-control's test_sample_system_prewarp, for the evaluator the loop tuning uses: z = e^{j w0 T}
    # maps to s = j w0, exactly up to the rounding of tan() (1e-12 relative covers it).
    from sysid.sampled import tustin_response

    red = paper_reduced()
    got = tustin_response(*red.tf(), [prewarp_hz], FS, prewarp_hz=prewarp_hz)[0]
    np.testing.assert_allclose(got, red.response(prewarp_hz), rtol=1e-12)
    if prewarp_hz >= 400.0:  # and without the prewarp it is off there: the test can fail
        plain = tustin_response(*red.tf(), [prewarp_hz], FS)[0]
        assert abs(plain / red.response(prewarp_hz) - 1) > 1e-3


def test_tustin_keeps_numerator_coefficients_scipy_would_drop():
    # 1000 kg, 1 MN/m at 200 kHz: the numerator is ~6e-15 (1 : 2 : 1), below the 1e-14 that
    # scipy.signal.bilinear's normalize() drops as a leading zero. Tustin keeps s = 0 -> z = 1, so
    # the static gain is 1/k; the filter's is 1/k to the rounding of a(1) = 2e-8 (1e-7 relative).
    num, den = [1.0], [1000.0, 10.0, 1e6]
    b, a = tustin(num, den, 2e5)
    assert len(b) == 3
    np.testing.assert_allclose(b / b[0], [1.0, 2.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(np.sum(b) / np.sum(a), 1e-6, rtol=1e-6)
    # A well-scaled numerator gives the same filter scaled: the power-of-two rescue is exact.
    b2, a2 = tustin([2.0**40], den, 2e5)
    np.testing.assert_array_equal(a2, a)
    np.testing.assert_array_equal(b2 / 2.0**40, b)


# ------------------------------------------------------------------------------- DiscreteFilter


def test_filter_steps_bit_for_bit_as_lfilter_and_resets(rng):
    from scipy.signal import lfilter

    filt = discretize_reduced(paper_reduced(), FS)
    force = rng.standard_normal(2000)
    ref = lfilter(filt.b, filt.a, force)
    stepped = np.array([filt.step(f) for f in force])
    # tdf2_step is scipy's recursion in scipy's order of operations: identical doubles.
    np.testing.assert_array_equal(stepped, ref)
    np.testing.assert_array_equal(filt.lfilter(force), ref)  # from rest, whatever the state
    assert filt.state.shape == (2,) and np.any(filt.state != 0)
    filt.reset()
    np.testing.assert_array_equal(filt.state, np.zeros(2))
    assert filt.step(force[0]) == ref[0]


def test_filter_normalises_pads_and_keeps_its_coefficients_read_only():
    from sysid.sampled import DiscreteFilter

    filt = DiscreteFilter([2.0], [2.0, -1.0], 1000.0, prewarp_hz=100)
    np.testing.assert_array_equal(filt.b, [1.0, 0.0])
    np.testing.assert_array_equal(filt.a, [1.0, -0.5])
    assert filt.order == 1 and filt.prewarp_hz == 100.0 and filt.reduced is None
    np.testing.assert_allclose(filt.poles(), [0.5])
    np.testing.assert_allclose(filt.response([0.0]), [2.0])  # 1 / (1 - 0.5) at z = 1
    with pytest.raises(ValueError):
        filt.b[0] = 3.0
    assert "prewarp_hz=100.0" in repr(filt)


def test_filter_of_the_reduced_model_knows_its_model_and_map():
    red = paper_reduced()
    filt = discretize_reduced(red, FS, prewarp_hz=72.0)
    assert filt.reduced == red and filt.method == "tustin" and filt.prewarp_hz == 72.0
    b, a = tustin(*red.tf(), FS, prewarp_hz=72.0)
    np.testing.assert_array_equal(filt.b, b)
    np.testing.assert_array_equal(filt.a, a)
    # Tustin's frequency warping: w_d = 2 fs tan(w T/2) ~ w (1 + (w T)^2/12); at 50 Hz the relative
    # shift is 1e-4 and the resonance (72 Hz, zeta 0.05) amplifies it to ~1e-3.
    f = np.array([1.0, 10.0, 50.0])
    np.testing.assert_allclose(discretize_reduced(red, FS).response(f), red.response(f), rtol=2e-3)


@pytest.mark.parametrize("b, a, fragment", [
    ([1.0, 0.0, 0.0], [1.0, -2.0, 1.0201], "outside the unit circle"),  # |p| = 1.01
    ([1.0, 0.0], [1.0, -1.0], "on or outside"),  # an integrator
    ([1.0], [0.0, 1.0], "a[0] = 0"),
    ([float("nan")], [1.0], "finite"),
])
def test_filter_refuses_what_it_cannot_run(b, a, fragment):
    from sysid.sampled import DiscreteFilter

    with pytest.raises(ParameterError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        DiscreteFilter(b, a, FS)


def test_a_model_at_the_warped_points_is_the_tustin_response():
    # The fits evaluate candidates as ReducedModel.at(tustin_s(f)); it is tustin_response's arithmetic
    # (Horner from the leading coefficient), so the two agree to the bit, prewarped or not.
    from sysid.sampled import tustin_response, tustin_s

    red = paper_reduced()
    f = np.geomspace(1.0, 2000.0, 300)
    for prewarp_hz in (None, 72.0):
        np.testing.assert_array_equal(red.at(tustin_s(f, FS, prewarp_hz=prewarp_hz)),
                                      tustin_response(*red.tf(), f, FS, prewarp_hz=prewarp_hz))


# ------------------------------------------------------------------ delayed zero-order hold


def _fine_simulation(num, den, fs_hz, delay_s, u, m=40):
    """The held input through G(s) simulated exactly on a grid m times finer, the output read at
    kT - tau: an independent construction of what zoh_filter and zoh_response describe (tau a
    whole number of fine steps)."""
    from scipy.signal import tf2ss

    from sysid.sampled import zoh_matrices

    A, B, C, _ = tf2ss(num, den)
    Ad, Bd = zoh_matrices(A, B, 1.0 / (fs_hz * m))
    lag = int(round(delay_s * fs_hz * m))
    x = np.zeros(A.shape[0])
    fine = np.empty(u.size * m)
    for k in range(u.size):
        for j in range(m):
            fine[k * m + j] = (C @ x)[0]
            x = Ad @ x + Bd[:, 0] * u[k]
    idx = np.arange(u.size) * m - lag
    return np.where(idx >= 0, fine[np.clip(idx, 0, None)], 0.0)


@pytest.mark.parametrize("delay_samples", [0.0, 3.0, 2.25, 0.6])
def test_zoh_filter_reproduces_the_held_input_through_the_delayed_plant(rng, delay_samples):
    from scipy.signal import lfilter

    from sysid.sampled import zoh_filter

    fs = 2000.0
    num, den = [1.0], np.polymul([0.05, 3.0, 1.2e4], [1.0 / (2 * np.pi * 300.0), 1.0])  # mode x drive pole
    u = rng.standard_normal(300)
    filt = zoh_filter(num, den, fs, delay_s=delay_samples / fs)
    expected = _fine_simulation(num, den, fs, delay_samples / fs, u)
    # the fine simulation is exact for a held input; what remains is rounding of 12000 steps
    np.testing.assert_allclose(lfilter(filt.b, filt.a, u), expected, rtol=0, atol=1e-9 * np.max(np.abs(expected)))
    assert np.flatnonzero(filt.b)[0] == int(np.floor(delay_samples)) + 1


def test_zoh_response_is_the_filters_response_and_the_plain_zoh_without_delay():
    from sysid.sampled import tf_zoh_response, zoh_filter, zoh_response

    fs = 5000.0
    num, den = [1.0], [0.12, 2.0, 2.4e4]
    f = np.geomspace(1.0, 2400.0, 50)
    np.testing.assert_allclose(zoh_response(num, den, f, fs), tf_zoh_response(num, den, f, fs), rtol=1e-13)
    for tau in (0.0, 1 / fs, 0.00137):
        np.testing.assert_allclose(zoh_filter(num, den, fs, delay_s=tau).response(f),
                                   zoh_response(num, den, f, fs, delay_s=tau), rtol=1e-9)
    # a whole-sample delay is exactly z^-d
    np.testing.assert_allclose(zoh_response(num, den, f, fs, delay_s=4 / fs),
                               tf_zoh_response(num, den, f, fs) * np.exp(-2j * np.pi * f * 4 / fs), rtol=1e-12)


def test_zoh_response_of_a_velocity_sensor_is_the_derivative_divided_by_jw():
    from sysid.sampled import zoh_response

    fs = 10000.0
    num, den = [1.0], [0.1, 1.0, 1e4]
    f = np.geomspace(1.0, 4000.0, 40)
    v = zoh_response(num, den, f, fs, delay_s=3.3e-4, output_order=1)
    direct = zoh_response([1.0, 0.0], den, f, fs, delay_s=3.3e-4) / (2j * np.pi * f)
    np.testing.assert_allclose(v, direct, rtol=1e-12)
    # far below the sample rate the sampled derivative over j w is the position response (to O(wT))
    low = f < fs / 200
    x = zoh_response(num, den, f, fs, delay_s=3.3e-4)
    np.testing.assert_allclose(v[low], x[low], rtol=0.02)


def test_zoh_filter_refuses_a_free_mass():
    from sysid.errors import ParameterError
    from sysid.sampled import zoh_filter

    with pytest.raises(ParameterError, match="on or outside the unit circle"):
        zoh_filter([1.0], [95.0, 200.0, 0.0], 1000.0)
