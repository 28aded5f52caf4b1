"""The time-domain passivity observer and controller (Hannaford and Ryu 2002) at the master's force port."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from sysid.cancellation.filter_design import default_cancellation_filter
from sysid.teleoperation.compensators import compensation_for
from sysid.teleoperation.controller import Controller, ControllerParams
from sysid.teleoperation.gain_sweep import sweep
from sysid.teleoperation.scenarios import ContactScenario
from sysid.teleoperation.simulate import simulate
from sysid.teleoperation.transparency import contact_figures
from sysid.testbed import DEFAULT_TESTBED

TB = DEFAULT_TESTBED
FS = TB.loop.rate_hz
T = 1.0 / FS
CANCEL_BA, _ = default_cancellation_filter(TB)


def observer(compensator="standard", lam=1.0, **kw):
    """A controller whose master force command is -lam Fs: with lam = 1 the force it applies is what it
    is told the sensor reads, negated."""
    p = ControllerParams(rate_hz=FS, delay_samples=1, lam=lam, kp=150.0, kd=0.1, force_limit_n=1e3,
                         slave_force_limit_n=1e3, compensation=compensation_for(compensator, FS, cancel_ba=CANCEL_BA),
                         position_range_m=np.inf, force_range_n=np.inf, **kw)
    return Controller(p)


def zoh_port(A, b, force):
    """A linear port x' = A x + b f with f held over each period, from rest: x at kT, k = 0 ... n
    (the exact solution over a period, expm of the augmented matrix)."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A, b
    E = expm(M * T)
    x = np.zeros((force.size + 1, n))
    for k, f in enumerate(force):
        x[k + 1] = E[:n, :n] @ x[k] + E[:n, n] * f
    return x


def observed(force, position):
    """The observer's energy after a port was driven by ``force`` (held over each period) through
    ``position`` (at kT): the controller at tick k + 1 reads the position at the end of period k and
    outputs that period's force, which the observer pairs with the period's displacement."""
    ctrl = observer()
    ctrl.step((position[0], 0.0, 0.0))  # at rest: no velocity yet, no force
    for f, x in zip(force, position[1:]):
        cmd = ctrl.step((x, 0.0, -f))
        assert cmd.master_force_n == f and cmd.passivity_damping_ns_per_m == 0.0
    return ctrl.state.energy_j


@pytest.mark.parametrize("port", ["mass", "damper", "mass on a spring"])
def test_the_observer_measures_the_work_done_on_a_known_port(rng, port):
    """A 1.2 s random force held over each period drives a port from rest; the work the force does is the
    energy the port holds at the end plus what it dissipated, computed from the port's exact motion:
    for a mass m the kinetic energy m v^2 / 2, for a damper b sum b v^2 T (v = f / b over each period),
    for a mass on a spring k x^2 / 2 + m v^2 / 2. The observer integrates the energy that flows into
    the controller's side of the port, which is minus that work (the controller pushes the port)."""
    m, b, k = 0.2, 6.0, 3000.0
    force = rng.standard_normal(6000)
    if port == "damper":  # b x' = f: x advances by f T / b over each period
        x = np.concatenate([[0.0], np.cumsum(force * T / b)])
        work = np.sum(b * (force / b) ** 2 * T)
    else:
        stiffness = k if port == "mass on a spring" else 0.0
        state = zoh_port(np.array([[0.0, 1.0], [-stiffness / m, 0.0]]), np.array([0.0, 1.0 / m]), force)
        x, v = state[:, 0], state[:, 1]
        work = 0.5 * m * v[-1] ** 2 + 0.5 * stiffness * x[-1] ** 2
    # 1e-9 relative: the observer's sum of f dx is the exact work of a force held over each period;
    # what is left is the rounding of 6000 products (1e-13 in practice). One period's misalignment of
    # force and displacement errs by percent.
    np.testing.assert_allclose(-observed(force, x), work, rtol=1e-9)
    assert work > 0


def test_the_controller_adds_exactly_the_damping_that_empties_the_observed_deficit():
    """Hannaford and Ryu's controller on one tick: with the observer at E = 1 mJ and a command that
    would put out 3 mJ at the measured velocity, the damping alpha = (3 - 1) mJ / (T v^2) brings the
    observed energy to zero, and the command is the network's force less alpha v."""
    ctrl = observer("passivity", lam=1.0)
    v = 0.02  # m/s
    ctrl.step((0.0, 0.0, 0.0))
    ctrl.state.energy_j = 1e-3
    F = 3e-3 / (T * v)  # T F v = 3 mJ out of the network
    cmd = ctrl.step((v * T, 0.0, -F))
    alpha = 2e-3 / (T * v * v)
    np.testing.assert_allclose(cmd.passivity_damping_ns_per_m, alpha, rtol=1e-12)
    np.testing.assert_allclose(cmd.master_force_n, F - alpha * v, rtol=1e-12)
    assert cmd.passivity_energy_j == 0.0
    np.testing.assert_allclose(ctrl.state.dissipated_j, 2e-3, rtol=1e-12)
    cmd = ctrl.step((v * T, 0.0, -F))  # no velocity now: no energy flows, nothing to add
    assert cmd.passivity_damping_ns_per_m == 0.0 and cmd.passivity_energy_j == 0.0 and cmd.master_force_n == F


@pytest.mark.parametrize("name", ["passivity", "cancellation+passivity"])
def test_with_the_controller_the_observed_energy_never_goes_below_zero(name):
    """On the bundled testbed (noise, quantisation, a stiff one-sided wall), at 20 and 100 times the gain
    the standard loop keeps: the observed energy stays >= 0 at every tick while the controller acts, and
    it is the sum of the port power T Ff_cmd v of the commands the controller actually gave (so the
    bookkeeping cannot hide a controller that dissipates less than it claims). Without the controller
    the same loop drives the observed energy far below zero."""
    comp = compensation_for(name, FS, cancel_ba=CANCEL_BA)
    std = compensation_for("standard", FS)
    strike = ContactScenario(approach_speed_m_s=0.05, press_depth_m=0.005, duration_s=1.2)
    tr = simulate(TB, lam=np.array([20.0, 100.0, 20.0]), compensation=[comp, comp, std], scenario=strike,
                  rng=np.random.default_rng(3))
    E, F = tr["passivity_energy_j"], tr["master_command_n"]
    xm = TB.master.encoder_resolution * np.round(tr["master_position_m"] / TB.master.encoder_resolution)
    v = np.diff(xm, axis=1, prepend=xm[:, :1]) * FS
    for i in range(2):
        assert E[i].min() >= 0.0
        assert tr.dissipated_j[i] > 0 and np.any(tr["passivity_damping_ns_per_m"][i] > 0)
        # 1e-12 J: the rounding of the recursion's sums over 6000 ticks (energies of order 1e-3 J)
        np.testing.assert_allclose(E[i], -np.cumsum(T * F[i] * v[i]), rtol=0, atol=1e-12)
    assert E[2].min() < -1e-3  # the standard loop at lambda 20 puts out millijoules: it is unstable
    assert tr.dissipated_j[2] == 0 and np.all(tr["passivity_damping_ns_per_m"][2] == 0)


def test_at_ten_times_the_standard_limit_cancellation_leaves_the_passivity_controller_little_to_do(rng):
    """At lambda 50 (the standard controller keeps 5 on this testbed: test_simulate) the loop without
    cancellation puts out energy every cycle near the structural mode and the passivity controller
    burns it, while with cancellation the loop hardly generates any: the cancelled loop dissipates
    (measured) 0.04 J against 3.0 J over the 2 s run, and its hand feels the press with a force error
    of 3 % against 91 % (the uncancelled loop's limit cycle: test below)."""
    figs = contact_figures(TB, [(compensation_for("passivity", FS), 50.0),
                                (compensation_for("cancellation+passivity", FS, cancel_ba=CANCEL_BA), 50.0)],
                           rng=rng)
    alone, cancelled = figs
    assert cancelled.force_error_rms < 0.5 * alone.force_error_rms
    assert cancelled.dissipated_j < 0.1 * alone.dissipated_j
    assert cancelled.stable


@pytest.mark.slow
def test_on_the_one_sided_wall_passivity_bounds_the_loop_and_with_cancellation_stabilises_it(rng):
    """A sweep to 100 on the bundled testbed's one-sided wall. cancellation+passivity is stable at every
    gain. passivity alone is not, and this is a limit of the one-port controller, not of the criterion:
    it keeps the contact (the slave never leaves the wall by the criterion's 20 um) and bounds the
    loop (no bounce, no runaway, no safe state) at every gain, but from lambda 15 on it holds an
    oscillation of the structural loop (70-90 Hz) of 3-10 um rms: the loop puts out energy each cycle
    and the controller dissipates it a tick later, which keeps the observed energy at zero and the
    limit cycle alive (it dissipates watts: 3 J over the 2 s run at lambda 50). Measured on seed
    20261213: largest stable gain 14.06 (bisected between the grid's 10 and 15), the gain just above
    it a bounded 80 Hz limit cycle of 3.0 um rms (neither growing nor decaying: 0.01 /s), 4.7-8.8 um
    rms from 20 to 100, the slave never more than 6.5 um off the wall; with cancellation 0.2 um rms
    at most."""
    grid = np.arange(5.0, 100.1, 5.0)
    comps = {nm: compensation_for(nm, FS, cancel_ba=CANCEL_BA) for nm in ("passivity", "cancellation+passivity")}
    res = sweep(TB, comps, grid, rng=rng)
    assert res.stable[1].all() and res.censored["cancellation+passivity"]
    alone = res.stable[0]
    assert 5.0 <= res.lambda_max["passivity"] <= 15.0
    assert np.all(res.max_gap_m[0] <= 20e-6)  # contact kept at every gain
    late = grid >= 20.0
    assert not alone[late].any()
    assert np.all((res.oscillation_rms_m[0][late] > 3e-6) & (res.oscillation_rms_m[0][late] < 15e-6))
    fail = res.failure["passivity"]
    assert fail.mode == "limit cycle" and 60.0 <= fail.frequency_hz <= 100.0
    tr = simulate(TB, lam=np.array([50.0, 100.0]), compensation=comps["passivity"], rng=np.random.default_rng(1))
    assert np.all(tr.dissipated_j > 0.5) and not tr.fault.any()


def test_the_passivity_compensators_have_no_linear_prediction_and_the_others_theirs():
    from sysid.teleoperation.gain_sweep import predicted_limits

    comps = {nm: compensation_for(nm, FS, cancel_ba=CANCEL_BA) for nm in ("standard", "passivity",
                                                                          "cancellation+passivity")}
    assert set(predicted_limits(TB, comps)) == {"standard"}


def test_a_latched_fault_freezes_the_observer():
    ctrl = observer("passivity", lam=5.0)
    for k in range(50):
        ctrl.step((1e-5 * k, 0.0, 0.3))
    E = ctrl.state.energy_j
    cmd = ctrl.step((np.nan, 0.0, 0.3))
    assert cmd.fault and cmd.master_force_n == 0.0 and cmd.passivity_energy_j == E
    assert ctrl.step((0.0, 0.0, 0.3)).passivity_energy_j == E
    ctrl.reset()
    assert ctrl.state.energy_j == 0.0 and ctrl.state.dissipated_j == 0.0


def test_a_passive_port_never_calls_the_controller(rng):
    """Energy can only flow into a damper: the controller never acts on it, and what it commands is the
    network's force unchanged."""
    b = 6.0
    force = rng.standard_normal(2000)
    x = np.concatenate([[0.0], np.cumsum(force * T / b)])
    ctrl = observer("passivity")
    ctrl.step((x[0], 0.0, 0.0))
    for f, xk in zip(force, x[1:]):
        cmd = ctrl.step((xk, 0.0, f))  # the controller is the damper's load: it pushes back with -f
        assert cmd.passivity_damping_ns_per_m == 0.0 and cmd.master_force_n == -f
    assert ctrl.state.energy_j > 0 and ctrl.state.dissipated_j == 0.0


def test_the_passivity_compensators_take_the_options_of_the_others():
    c = compensation_for("cancellation+passivity", FS, cancel_ba=CANCEL_BA)
    assert c.passivity and c.cancel_ba is not None
    assert compensation_for("passivity", FS).passivity and compensation_for("passivity", FS).cancel_ba is None
    with pytest.raises(ValueError, match="needs a filter"):
        compensation_for("cancellation+passivity", FS)
    with pytest.raises(ValueError, match="share comm_delay_samples"):
        from sysid.teleoperation.controller import BatchController

        p = ControllerParams.from_testbed(TB, lam=1.0)
        BatchController([p, replace(p, comm_delay_samples=3)])
