"""The controller: the equations of sysid/teleoperation/controller.py, exactly, plus saturation and the safe state."""

import numpy as np
import pytest
from scipy.signal import bilinear, butter, lfilter

from sysid.errors import ParameterError
from sysid.teleoperation.compensators import (
    COMPENSATORS,
    STANDARD,
    Compensation,
    compensation_for,
)
from sysid.teleoperation.controller import (
    BatchController,
    Controller,
    ControllerParams,
    Measurements,
)
from sysid.testbed import DEFAULT_TESTBED

FS = 5000.0


def params(lam=3.0, compensation=STANDARD, delay=1, **kw):
    opts = dict(rate_hz=FS, delay_samples=delay, lam=lam, mu=1.0, kp=150.0, kd=0.1, force_limit_n=20.0,
                slave_force_limit_n=20.0)
    opts.update(kw)
    return ControllerParams(compensation=compensation, **opts)


def make(lam=3.0, compensation=STANDARD, delay=1, **kw):
    return Controller(params(lam, compensation, delay, **kw))


def cancel_ba():
    b, a = bilinear([1.0], [0.16, 4.5, 33000.0], fs=FS)
    return b / a[0], a / a[0]


def random_measurements(rng, n):
    xm = 1e-3 * np.cumsum(rng.standard_normal(n)) / 30
    xs = xm + 1e-4 * rng.standard_normal(n)
    fs = np.abs(rng.standard_normal(n))
    return xm, xs, fs


def run(c, xm, xs, fs):
    return [c.step(Measurements(*m)) for m in zip(xm, xs, fs, strict=True)]


def test_standard_is_minus_lambda_times_force_and_pd_on_error(rng):
    c = make(lam=4.0)
    xm, xs, fs = random_measurements(rng, 50)
    out = run(c, xm, xs, fs)
    F = np.array([o.master_force_n for o in out])
    u = np.array([o.slave_force_n for o in out])
    # Eq. 1's feedback, Ff = -lam Fs (no filter, no damping): exact.
    np.testing.assert_allclose(F, -4.0 * fs, rtol=1e-15)
    e = xm - xs  # mu = 1, no cancellation: xc = xm
    e_prev = np.concatenate([[e[0]], e[:-1]])
    np.testing.assert_allclose(u, 150.0 * e + 0.1 * FS * (e - e_prev), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_cancellation_runs_on_the_applied_force(rng, delay):
    b, a = cancel_ba()
    c = make(lam=5.0, compensation=Compensation(cancel_ba=(b, a)), delay=delay)
    xm, xs, fs = random_measurements(rng, 200)
    out = run(c, xm, xs, fs)
    F = np.array([o.master_force_n for o in out])
    applied = np.concatenate([np.zeros(delay), F[: len(F) - delay]])
    xhat = np.array([o.cancel_estimate_m for o in out])
    # x_hat[k] = lfilter(b, a, Ff_applied)[k] (sysid.teleoperation.internal_loop's convention); same arithmetic order.
    np.testing.assert_allclose(xhat, lfilter(b, a, applied), rtol=1e-10, atol=1e-18)
    xc = np.array([o.slave_command_m for o in out])
    np.testing.assert_allclose(xc, xm - xhat, rtol=1e-12, atol=1e-18)


def test_batch_equals_scalar_controllers_exactly(rng):
    b, a = cancel_ba()
    comps = [compensation_for(nm, FS, cancel_ba=(b, a)) for nm in COMPENSATORS]
    lams = [2.0, 9.0, 4.0, 6.0, 30.0, 12.0, 25.0]  # 30 saturates the master's motor
    each = [params(lam=lam, compensation=cp) for lam, cp in zip(lams, comps, strict=True)]
    n = len(each)
    batch = BatchController(each)
    singles = [Controller(p) for p in each]
    xm, xs, fs = random_measurements(rng, 300)
    fs[150] = np.nan  # a broken force sensor reading: every element latches its safe state
    for k in range(300):
        ob = batch.step((np.full(n, xm[k]), np.full(n, xs[k]), np.full(n, fs[k])))
        for i, s in enumerate(singles):
            os_ = s.step((xm[k], xs[k], fs[k]))
            # Element i runs Controller.step's law on its element: equal bit for bit, the safe
            # state's zeros included (and the sign of a zero).
            for field in os_._fields:
                got, want = np.float64(getattr(ob, field)[i]), np.float64(getattr(os_, field))
                assert got.view(np.uint64) == want.view(np.uint64), (k, i, field)
    for name in ("saturated_ticks", "energy_j", "dissipated_j"):
        np.testing.assert_array_equal(getattr(batch.state, name), [getattr(s.state, name) for s in singles])
    np.testing.assert_array_equal(batch.state.fault_tick, [150] * n)
    assert singles[4].state.saturated_ticks > 0
    assert singles[5].state.dissipated_j > 0 and singles[6].state.dissipated_j > 0  # the passivity controllers act


def test_filters_and_damping_follow_their_equations(rng):
    xm, xs, fs = random_measurements(rng, 100)
    kb, ka = butter(2, 60.0, fs=FS)
    c = make(lam=3.0, compensation=Compensation(force_filter_ba=(kb, ka)))
    F = np.array([o.master_force_n for o in run(c, xm, xs, fs)])
    np.testing.assert_allclose(F, -3.0 * lfilter(kb, ka, fs), rtol=1e-10, atol=1e-14)  # Eq. 4
    c = make(lam=3.0, compensation=Compensation(damping=5.0))
    F = np.array([o.master_force_n for o in run(c, xm, xs, fs)])
    v = np.concatenate([[0.0], np.diff(xm)]) * FS
    np.testing.assert_allclose(F, -3.0 * fs - 5.0 * v, rtol=1e-10, atol=1e-14)  # Eq. 2
    c = make(lam=3.0, compensation=Compensation(command_filter_ba=(kb, ka)))
    xc = np.array([o.slave_command_m for o in run(c, xm, xs, fs)])
    np.testing.assert_allclose(xc, lfilter(kb, ka, xm), rtol=1e-10, atol=1e-18)  # Eq. 3


def test_saturation_at_the_force_limit():
    c = make(lam=50.0)
    out = c.step((0.0, 0.0, 1.0))  # -50 N asked
    assert out.master_force_n == -20.0
    assert c.state.saturated_ticks == 1
    out = c.step((0.0, 0.0, 0.1))  # -5 N: within the limit
    assert out.master_force_n == pytest.approx(-5.0, rel=1e-15)
    assert c.state.saturated_ticks == 1


@pytest.mark.parametrize("bad", [(np.nan, 0.0, 0.1), (0.0, np.inf, 0.1), (0.0, 0.0, np.nan), (2.0, 0.0, 0.1),
                                 (0.0, 0.0, 1e6)])
def test_safe_state_latches_on_bad_sensor_values(bad):
    c = make(lam=3.0, compensation=Compensation(cancel_ba=cancel_ba()))
    for _ in range(5):
        out = c.step((1e-3, 0.0, 0.2))
        assert not out.fault and out.master_force_n != 0
    out = c.step(bad)
    assert out.fault and out.master_force_n == 0.0 and out.slave_force_n == 0.0
    assert c.state.fault_tick == 5
    for _ in range(3):  # good values again: the fault stays latched (motors off)
        out = c.step((1e-3, 0.0, 0.2))
        assert out.fault and out.master_force_n == 0.0 and out.slave_force_n == 0.0
    c.reset()
    out = c.step((1e-3, 0.0, 0.2))
    assert not out.fault and out.master_force_n == pytest.approx(-0.6)


def test_batch_safe_state_is_per_element():
    c = BatchController([params(lam=lam) for lam in (2.0, 3.0, 4.0)])
    c.step((np.zeros(3), np.zeros(3), np.full(3, 0.1)))
    out = c.step((np.zeros(3), np.zeros(3), np.array([0.1, np.nan, 0.1])))
    np.testing.assert_array_equal(out.fault, [False, True, False])
    np.testing.assert_allclose(out.master_force_n, [-0.2, 0.0, -0.4], rtol=1e-15)
    np.testing.assert_array_equal(c.state.fault_tick, [-1, 1, -1])


def test_params_normalise_the_filters_once():
    b, a = cancel_ba()
    p = params(compensation=Compensation(cancel_ba=(2 * b[:2], 2 * a)))  # b shorter than a, a[0] = 2
    assert p.cancel_filter is not None
    assert p.cancel_filter.a[0] == 1.0 and len(p.cancel_filter.b) == len(p.cancel_filter.a) == 3
    assert p.cancel_filter.b[2] == 0.0
    assert p.force_filter.is_identity and p.command_filter.is_identity
    assert params().cancel_filter is None
    tb = DEFAULT_TESTBED
    q = ControllerParams.from_testbed(tb, lam=2.0)
    assert (q.rate_hz, q.delay_samples, q.kp, q.force_limit_n) == (tb.loop.rate_hz, tb.loop.delay_samples,
                                                                   tb.slave.kp, tb.master.force_limit)


def test_bad_options_are_refused():
    with pytest.raises(ParameterError, match="not one of"):
        compensation_for("notch", FS)
    with pytest.raises(ParameterError, match="needs a filter"):
        compensation_for("cancellation", FS)
    with pytest.raises(ParameterError, match="Nyquist"):
        compensation_for("force_filter", FS, force_cutoff_hz=3000.0)
    with pytest.raises(ParameterError, match="unit circle"):
        make(compensation=Compensation(cancel_ba=([1.0], [1.0, -1.5])))
    with pytest.raises(ParameterError, match="delay_samples"):
        make(delay=1.5)
    with pytest.raises(ParameterError, match="lam"):
        make(lam=-1.0)
    with pytest.raises(ParameterError, match="mu"):
        make(mu=0.0)
    with pytest.raises(ParameterError, match="local damping"):
        make(compensation=Compensation(damping=float("nan")))
    with pytest.raises(ParameterError, match="share delay_samples"):
        BatchController([params(delay=1), params(delay=2)])
    with pytest.raises(ParameterError, match="ControllerParams"):
        Controller(Compensation())


@pytest.mark.parametrize("delay", [1, 7])
def test_the_communication_delay_holds_the_force_and_the_command_in_their_channels(rng, delay):
    """With D ticks each way the master's side feels the force read D ticks earlier and the slave's side
    follows the command sent D ticks earlier; before the first tick each channel held its first value."""
    xm, xs, fs = random_measurements(rng, 60)
    out = run(make(lam=4.0, comm_delay_samples=delay), xm, xs, fs)
    late = np.maximum(np.arange(60) - delay, 0)
    F = np.array([o.master_force_n for o in out])
    np.testing.assert_array_equal(F, -4.0 * fs[late])  # Eq. 1 on the delayed reading: exact
    e = xm[late] - xs  # mu = 1, no cancellation: xc = xm, as sent
    e_prev = np.concatenate([[e[0]], e[:-1]])
    u = np.array([o.slave_force_n for o in out])
    np.testing.assert_allclose(u, 150.0 * e + 0.1 * FS * (e - e_prev), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal([o.slave_command_m for o in out], xm)  # what the master's side sends
    with pytest.raises(ParameterError, match="comm_delay_samples"):
        make(comm_delay_samples=2.5)
