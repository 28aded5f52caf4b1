"""The closed-loop simulator against the linear analysis, the criterion, and the safety behaviour."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.signal import butter, hilbert, sosfiltfilt

from sysid.cancellation.filter_design import reduced_from_truth, tustin_ba
from sysid.errors import ParameterError
from sysid.sampled import zoh_matrices
from sysid.teleoperation.compensators import Compensation, compensation_for
from sysid.teleoperation.controller import Controller
from sysid.teleoperation.criterion import contact_stable
from sysid.teleoperation.gain_sweep import sweep
from sysid.teleoperation.internal_loop import lambda_max
from sysid.teleoperation.scenarios import ContactScenario
from sysid.teleoperation.simulate import SimulationOptions, simulate
from sysid.testbed import DEFAULT_TESTBED, DriveParams, SensorParams

TB = DEFAULT_TESTBED
FS = TB.loop.rate_hz
# The bundled testbed's master behind a drive pole and a latency of 6.15 ticks (whole and fractional).
CHAINED = replace(TB, name="chained", drive=DriveParams(pole_hz=400.0), sensor=SensorParams(latency_s=0.00123))


def closed_loop_matrix(testbed, lam, *, mu=1.0, cancel_ba=None):
    """Phi of the linear (always-in-contact) closed loop, built here from the equations, independently
    of sysid.teleoperation.simulate: state [Xm(4), p, v, Ff fifo (d), u fifo (d), e_prev, cancel filter
    state, the channels' Fs fifo (D), xc fifo (D)]."""
    A, B, _, _ = testbed.master_model().state_space()
    Ad, Bd = zoh_matrices(A, B, 1 / FS)
    sl, env = testbed.slave, testbed.environment
    Ac = np.array([[0, 1], [-env.stiffness / sl.mass, -env.damping / sl.mass]])
    Pc, Gc = zoh_matrices(Ac, np.array([[0], [1 / sl.mass]]), 1 / FS)
    d = testbed.loop.delay_samples
    b, a = cancel_ba if cancel_ba is not None else (np.zeros(3), np.array([1.0, 0, 0]))
    nz = len(a) - 1
    D = testbed.loop.comm_delay_samples
    c0 = 7 + 2 * d + nz  # where the channels' fifos start
    n = c0 + 2 * D

    def step(s):
        Xm, p, v = s[:4], s[4], s[5]
        fF, fu, e_prev, z = s[6:6 + d], s[6 + d:6 + 2 * d], s[6 + 2 * d], s[7 + 2 * d:c0].copy()
        cF, cX = s[c0:c0 + D], s[c0 + D:]
        Fs = env.stiffness * p + env.damping * v
        F = -lam * (cF[0] if D else Fs)
        F_app = fF[0] if d else F
        xhat = b[0] * F_app + z[0]
        for i in range(nz - 1):
            z[i] = z[i + 1] + b[i + 1] * F_app - a[i + 1] * xhat
        z[nz - 1] = b[nz] * F_app - a[nz] * xhat
        xc = mu * (Xm[0] - xhat)
        e = (cX[0] if D else xc) - p
        u = sl.kp * e + sl.kd * FS * (e - e_prev)
        u_app = fu[0] if d else u
        out = np.zeros(n)
        out[:4] = Ad @ Xm + Bd[:, 0] * F_app
        out[4:6] = Pc @ np.array([p, v]) + Gc[:, 0] * u_app
        out[6:6 + d] = np.append(fF[1:], F)
        out[6 + d:6 + 2 * d] = np.append(fu[1:], u)
        out[6 + 2 * d] = e
        out[7 + 2 * d:c0] = z
        out[c0:c0 + D] = np.append(cF[1:], Fs)
        out[c0 + D:] = np.append(cX[1:], xc)
        return out

    return np.column_stack([step(col) for col in np.eye(n)])


def spectral_radius(testbed, lam, **kw):
    return np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(testbed, lam, **kw))))


@pytest.mark.parametrize("comm_delay", [0, 5, 50])
@pytest.mark.parametrize("with_cancellation", [False, True])
def test_eigenvalues_cross_the_unit_circle_at_the_nyquist_limit(with_cancellation, comm_delay):
    tb = replace(TB, loop=replace(TB.loop, comm_delay_samples=comm_delay))  # 0, 1 and 10 ms each way
    ba = tustin_ba(reduced_from_truth(TB.master_model()), FS) if with_cancellation else None
    lim = lambda_max(TB.master_model(), tb, compensation=Compensation(cancel_ba=ba)).lambda_max
    # Two independent routes to the same limit: Nyquist of L1 (sysid.teleoperation.internal_loop) and the closed-loop
    # eigenvalues; 2 % brackets the grid interpolation of the Nyquist crossing.
    assert spectral_radius(tb, 0.98 * lim, cancel_ba=ba) < 1.0 < spectral_radius(tb, 1.02 * lim, cancel_ba=ba)
    if comm_delay:  # the delay costs gain: the loop without it would be predicted far too high
        assert lim < 0.9 * lambda_max(TB.master_model(), TB, compensation=Compensation(cancel_ba=ba)).lambda_max


def test_linear_contact_decays_at_the_dominant_pole_rate():
    lam = 4.5
    eig = np.linalg.eigvals(closed_loop_matrix(TB, lam))
    # The dominant pole is the lightly damped contact-loop mode near the structural resonance.
    osc = eig[np.abs(eig.imag) > 1e-6]
    z = osc[np.argmax(np.abs(osc))]
    rate_s = FS * np.log(np.abs(z))  # envelope exponent [1/s]
    f_hz = abs(np.angle(z)) * FS / (2 * np.pi)
    tr = simulate(TB.ideal(), lam=lam, record=("slave_position_m",), scenario=ContactScenario(duration_s=3.0),
                  options=SimulationOptions(bilateral=True))
    x = sosfiltfilt(butter(4, [f_hz / 1.5, f_hz * 1.5], "bandpass", fs=FS, output="sos"), tr["slave_position_m"][0])
    env = np.abs(hilbert(x))
    t = tr.time_s
    sel = (t > tr.hold_start_s + 0.2) & (t < 2.0)  # clear of the zero-phase filter's end transient
    slope = np.polyfit(t[sel], np.log(env[sel]), 1)[0]
    # 3 %: the next-slowest oscillating mode decays 35x faster and lies outside the band; what is
    # left is the envelope estimate's ripple (the match is 0.1 % in practice).
    np.testing.assert_allclose(slope, rate_s, rtol=0.03)


def test_criterion_separates_clearly_stable_and_unstable(rng):
    tr = simulate(TB, lam=np.array([2.0, 12.0]), rng=rng, record=("slave_position_m", "feedback_force_n"))
    v = contact_stable(tr)
    assert v.stable[0] and not v.stable[1]
    # Clearly: the stable run stays pressed (never off the wall) and rings far below the tolerance;
    # the unstable one leaves the wall or rings at several times the tolerances.
    assert v.max_gap_m[0] < 0 and v.oscillation_rms_m[0] < 0.1 * 3e-6
    assert v.max_gap_m[1] > 20e-6 or v.oscillation_rms_m[1] > 3 * 3e-6


def test_safe_state_on_a_nan_force_reading(rng):
    tr = simulate(TB, lam=np.array([3.0, 3.0]), rng=rng, options=SimulationOptions(fault_at_tick=3000))
    assert np.all(tr.fault) and np.all(tr.fault_tick == 3000)
    F = tr["feedback_force_n"]
    d = TB.loop.delay_samples
    assert np.any(np.abs(F[:, 2000:3000]) > 0.05)  # force feedback was on, in contact
    # From the fault on, the commands are zero; the applied force is zero once the delay line empties
    # (all that remains is the DAC's actuator noise).
    assert np.all(np.abs(F[:, 3000 + d + 1:]) < 6 * TB.master.actuator_noise)


def test_saturation_bounds_the_applied_force():
    tr = simulate(TB.ideal(), lam=np.array([40.0]), record=("feedback_force_n",))
    assert tr.saturated_ticks[0] > 0
    assert np.max(np.abs(tr["feedback_force_n"])) <= TB.master.force_limit


def test_scenario_path_integrates_its_velocity_and_ends_pressed():
    sc = ContactScenario()
    t = np.linspace(0, sc.duration_s, 200001)
    x, v = sc.path(t, 0.01)
    # Trapezoidal integral of the velocity on a 10 us grid: error ~1e-12 m.
    np.testing.assert_allclose(x - x[0], np.concatenate([[0], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(t))]),
                               atol=1e-9)
    assert x[0] == pytest.approx(0.01 - sc.start_gap_m)
    assert x[-1] == pytest.approx(0.01 + sc.press_depth_m, rel=1e-12)
    assert v.max() == pytest.approx(sc.approach_speed_m_s, rel=1e-6)


def test_standard_limit_by_simulation_matches_the_prediction(rng):
    pred = lambda_max(TB.master_model(), TB).lambda_max
    res = sweep(TB, {"standard": compensation_for("standard", FS)}, np.arange(4.0, 7.01, 0.5), rng=rng)
    # Simulation and linear analysis agree within 20 % (here the grid step, 0.5, is 9 % of the limit).
    assert abs(res.lambda_max["standard"] - pred) <= 0.2 * pred
    assert 4 <= pred <= 6  # the calibration of the testbed (data/README.md)


def test_cli_sweep_json_contract(tmp_path):
    import json

    from click.testing import CliRunner

    from cli.main import cli

    out = tmp_path / "sweep.json"
    r = CliRunner().invoke(cli, ["run-controller", "--compensators", "standard", "--sweep", "4:6:2",
                                 "--json", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    # 4 stable, 6 unstable (predicted 5.56): the limit bisected between them to 2 %, confirmed in every
    # strike; the failure is the bracket's unstable end
    lo, hi = d["lambda_max_bracket"]["standard"]
    assert 4.0 <= lo == d["lambda_max"]["standard"] < hi <= 6.0 and hi - lo <= 0.02 * lo
    assert d["stable"]["standard"] == [True, False] and d["stable_again"]["standard"] == []
    assert d["search"]["strikes"] == 8 and d["search"]["duration_s"] == 2.0  # 16 periods of 74 Hz fit
    assert d["predicted_lambda_max"]["standard"] == pytest.approx(5.56, abs=0.01)
    assert "contact" in d["criterion"]
    assert d["failure"]["standard"]["lambda"] == hi
    assert d["failure"]["standard"]["mode"] in ("contact lost", "oscillating")
    assert 60 < d["failure"]["standard"]["frequency_hz"] < 85  # the structural mode's loop (73.9 Hz)
    assert set(d["transparency"]["standard"]) >= {"tracking_rms_error_m", "tracking_lag_s", "felt_hf_share"}
    r = CliRunner().invoke(cli, ["run-controller", "--compensators", "standard", "--sweep", "4:6:2",
                                 "--json", str(out)])
    assert r.exit_code == 1 and "--force" in r.output  # refuses to overwrite


@pytest.mark.parametrize("args, code, text", [
    (["--lambda", "3", "--sweep", "1:4:1"], 2, "at most one of"),
    (["--lambdas", "standard=3", "--lambda", "3"], 2, "at most one of"),
    (["--lambdas", "standard=3", "--compensators", "standard,cancellation"], 2, "no gain for cancellation"),
    (["--lambdas", "standard=-3", "--compensators", "standard"], 2, "a positive gain"),
    (["--lambdas", "damping=3", "--compensators", "standard"], 2, "not among the compensators run"),
    (["--sweep", "1:4"], 2, "LO:HI:STEP"),
    (["--sweep", "5:1:1"], 2, "LO <= HI"),
    (["--lambda", "3", "--compensators", "standard,bogus"], 2, "not one of"),
])
def test_cli_refuses_bad_options(args, code, text):
    from click.testing import CliRunner

    from cli.main import cli

    r = CliRunner().invoke(cli, ["run-controller", *args])
    assert r.exit_code == code and text in r.output, r.output


@pytest.mark.parametrize("lam, bilateral", [(3.0, False), (12.0, False), (4.5, True)])
def test_a_run_alone_equals_the_same_run_in_a_batch(lam, bilateral):
    # Quantisation on, noise off (noise draws depend on the batch's shape).
    tb = replace(TB, master=replace(TB.master, actuator_noise=0.0), slave=replace(TB.slave, force_sensor_noise=0.0))
    ba = tustin_ba(reduced_from_truth(TB.master_model()), FS)
    comp = compensation_for("cancellation", FS, cancel_ba=ba)
    opts, sc = SimulationOptions(bilateral=bilateral), ContactScenario(duration_s=0.8)  # strike and bounce
    one = simulate(tb, lam=lam, compensation=comp, scenario=sc, options=opts)
    two = simulate(tb, lam=np.array([lam, 2.0]), compensation=comp, scenario=sc, options=opts)
    for name, x in one.signals.items():
        # The plant's steppers differ only in the order of floating-point sums (written out vs
        # BLAS): 1e-9 m / 1e-6 N absolute, far below one encoder count or DAC step.
        tol = 1e-6 if name.endswith("_n") else 1e-9
        np.testing.assert_allclose(x[0], two[name][0], atol=tol, err_msg=name)
    np.testing.assert_array_equal(one.saturated_ticks, two.saturated_ticks[:1])


def test_each_run_of_a_batch_can_have_its_own_noise():
    """With one generator per run, a run of the batch is the run alone with that generator: its own
    sensor and actuator noise, whoever shares the batch (the strikes of a limit search,
    sysid.teleoperation.limit_search). Runs given one generator object share its noise, as every run
    of a batch does with a single generator."""
    sc, lam = ContactScenario(duration_s=0.4), np.array([3.0, 3.0, 6.0])
    batch = simulate(TB, lam=lam, scenario=sc, rng=[np.random.default_rng(s) for s in (1, 2, 1)])
    for i, seed in enumerate((1, 2, 1)):
        alone = simulate(TB, lam=lam[i], scenario=sc, rng=np.random.default_rng(seed))
        for name, x in alone.signals.items():
            tol = 1e-6 if name.endswith("_n") else 1e-9  # the steppers' order of sums, as above
            np.testing.assert_allclose(batch[name][i], x[0], atol=tol, err_msg=f"run {i} {name}")
    assert np.any(np.abs(batch["sensed_force_n"][0] - batch["sensed_force_n"][1]) > 1e-3)  # two noises
    g = np.random.default_rng(2)
    shared = simulate(TB, lam=np.full(3, 3.0), scenario=sc, rng=[g, np.random.default_rng(1), g])  # one generator twice
    np.testing.assert_allclose(shared["sensed_force_n"][[0, 2]], batch["sensed_force_n"][[1, 1]], atol=1e-6)
    with pytest.raises(ParameterError, match="one per run"):
        simulate(TB, lam=lam, scenario=sc, rng=[np.random.default_rng(1)] * 2)


def quantized(x, step):
    """An encoder's reading of the true position x: the nearest multiple of its step (half to even)."""
    return x if step <= 0 else step * np.round(x / step)


def assert_commands_are_controller_steps(testbed, trace, compensations, mu=1.0):
    """Every command in the trace is what Controller.step -- the object a real loop runs -- returns for
    that run's sensor readings, bit for bit (the signs of zeros too)."""
    for i, comp in enumerate(compensations):
        ctrl = Controller.from_testbed(testbed, lam=float(trace.lam[i]), mu=mu, compensation=comp)
        xm = quantized(trace["master_position_m"][i], testbed.master.encoder_resolution)
        xs = quantized(trace["slave_position_m"][i], testbed.slave.encoder_resolution)
        steps = [ctrl.step(m) for m in zip(xm.tolist(), xs.tolist(), trace["sensed_force_n"][i].tolist())]
        for signal, field in (("master_command_n", "master_force_n"), ("slave_command_m", "slave_command_m"),
                              ("cancel_estimate_m", "cancel_estimate_m"), ("passivity_energy_j", "passivity_energy_j"),
                              ("passivity_damping_ns_per_m", "passivity_damping_ns_per_m")):
            replayed = np.array([getattr(c, field) for c in steps])
            np.testing.assert_array_equal(trace[signal][i].view(np.uint64), replayed.view(np.uint64),
                                          err_msg=f"run {i} {signal}")
        st = ctrl.state
        assert (trace.fault[i], trace.fault_tick[i], trace.saturated_ticks[i]) == (st.fault, st.fault_tick,
                                                                                    st.saturated_ticks)
        assert trace.dissipated_j[i] == st.dissipated_j


@pytest.mark.parametrize("name, lam, delay, bilateral, fault_at", [
    ("standard", 3.0, 1, False, None),
    ("cancellation", 12.0, 1, False, None),  # strikes and bounces: contact made and lost, sub-steps
    ("cancellation", 40.0, 0, False, None),  # saturates
    ("damping", 4.5, 2, True, None),
    ("command_filter", 8.0, 6, False, 2500),  # a long delay line; a fault
    ("force_filter", 5.0, 1, False, None),
])
def test_the_simulated_commands_are_controller_steps(name, lam, delay, bilateral, fault_at, testbed=TB):
    # Noise and quantisation on; one run alone (floats) and the same run beside another (arrays).
    tb = replace(testbed, loop=replace(testbed.loop, delay_samples=delay))
    comp = compensation_for(name, FS, cancel_ba=tustin_ba(reduced_from_truth(TB.master_model()), FS))
    opts = SimulationOptions(bilateral=bilateral, fault_at_tick=fault_at)
    sc = ContactScenario(duration_s=0.6)
    alone = simulate(tb, lam=lam, compensation=comp, scenario=sc, rng=np.random.default_rng(7), options=opts)
    assert_commands_are_controller_steps(tb, alone, [comp])
    if fault_at is not None:
        assert alone.fault[0] and alone.fault_tick[0] == fault_at
    if lam == 40.0:
        assert alone.saturated_ticks[0] > 0
    standard = compensation_for("standard", FS)
    batch = simulate(tb, lam=np.array([lam, 2.0]), compensation=[comp, standard], scenario=sc,
                     rng=np.random.default_rng(7), options=opts)
    assert_commands_are_controller_steps(tb, batch, [comp, standard])


@pytest.mark.parametrize("name, lam, delay, bilateral", [
    ("standard", 3.0, 1, False),
    ("cancellation", 12.0, 1, False),
    ("damping", 4.5, 2, True),
])
def test_the_simulated_commands_are_controller_steps_through_a_drive_chain(name, lam, delay, bilateral):
    test_the_simulated_commands_are_controller_steps(name, lam, delay, bilateral, None, testbed=CHAINED)


@pytest.mark.parametrize("testbed", [CHAINED, replace(CHAINED, drive=None), replace(CHAINED, sensor=None)],
                         ids=["pole-and-latency", "latency", "pole"])
def test_the_simulated_master_is_the_chained_zoh_response_to_the_commanded_force(testbed):
    # The master's motion is its response to the hand's anchor (the run at lambda = 0: no force) plus
    # the exported-filter form of e^{-s tau} Gf(s) D(s) (sysid.sampled.zoh_filter) run on the
    # recorded command: an independent route through scipy's lfilter. Noise and quantisation off;
    # one run alone (floats) and a batch (arrays).
    from scipy.signal import lfilter

    from sysid.sampled import zoh_filter

    tb = testbed.ideal()
    sc = ContactScenario(duration_s=0.6)
    comp = compensation_for("cancellation", FS, cancel_ba=tustin_ba(reduced_from_truth(TB.master_model()), FS))
    record = ("master_position_m", "feedback_force_n")
    anchor = simulate(tb, lam=0.0, compensation=comp, scenario=sc, record=record)["master_position_m"][0]
    chain = tb.drive_chain()
    filt = zoh_filter(*chain.tf(tb.master_model(), sensor=False), FS, delay_s=chain.delay_s)
    for lam in (3.0, np.array([3.0, 8.0])):
        tr = simulate(tb, lam=lam, compensation=comp, scenario=sc, record=record)
        for r in range(tr["master_position_m"].shape[0]):
            forced = lfilter(filt.b, filt.a, tr["feedback_force_n"][r])
            assert np.max(np.abs(forced)) > 1e-4  # the force moves the master by a tenth of a millimetre or more
            # 1e-9 m: the direct-form filter's rounding with poles within 4e-3 of z = 1 (3e-10 in
            # practice); one tick of delay too many or too few errs by 1e-5 m.
            np.testing.assert_allclose(tr["master_position_m"][r], anchor + forced, rtol=0, atol=1e-9)


@pytest.mark.parametrize("lam", [3.0, 12.0])
def test_a_run_alone_equals_the_same_run_in_a_batch_through_a_drive_chain(lam):
    tb = replace(CHAINED, master=replace(CHAINED.master, actuator_noise=0.0),
                 slave=replace(CHAINED.slave, force_sensor_noise=0.0))
    sc = ContactScenario(duration_s=0.8)
    one = simulate(tb, lam=lam, scenario=sc)
    two = simulate(tb, lam=np.array([lam, 2.0]), scenario=sc)
    for name, x in one.signals.items():
        # As without the chain: the steppers differ only in the order of floating-point sums.
        tol = 1e-6 if name.endswith("_n") else 1e-9
        np.testing.assert_allclose(x[0], two[name][0], atol=tol, err_msg=name)


def test_the_drives_saturation_clips_the_command():
    tb = replace(TB, drive=DriveParams(saturation=5.0)).ideal()
    tr = simulate(tb, lam=np.array([40.0]), record=("feedback_force_n",))
    assert tr.force_limit_n == 5.0 and np.max(np.abs(tr["feedback_force_n"])) == 5.0


def test_the_simulated_commands_are_controller_steps_with_a_high_order_filter_and_scaled_position():
    # A 4th-order force filter, mu != 1 and a subset of the signals.
    comp = compensation_for("force_filter", FS, filter_order=4)
    record = ("slave_position_m", "feedback_force_n", "hand_force_n", "master_position_m", "sensed_force_n",
              "master_command_n", "slave_command_m", "cancel_estimate_m", "passivity_energy_j",
              "passivity_damping_ns_per_m")
    tr = simulate(TB, lam=3.0, compensation=comp, scenario=ContactScenario(duration_s=0.6),
                  rng=np.random.default_rng(3), record=record, options=SimulationOptions(mu=0.5))
    assert list(tr.signals) == list(record)
    assert_commands_are_controller_steps(TB, tr, [comp], mu=0.5)


def test_a_batch_with_one_scenario_per_run_equals_separate_batches():
    from sysid.teleoperation.scenarios import TrackingScenario

    tb = TB.ideal()
    track, contact = TrackingScenario(duration_s=1.0), ContactScenario(duration_s=1.0)
    sig = ("slave_position_m", "hand_force_n", "contact_force_n")
    both = simulate(tb, lam=np.array([4.0, 4.0, 6.0]), scenario=[track, contact, contact], record=sig)
    a = simulate(tb, lam=np.array([4.0, 2.0]), scenario=track, record=sig)
    b = simulate(tb, lam=np.array([4.0, 6.0]), scenario=contact, record=sig)
    for s in sig:
        # The runs of a batch are independent; only the matrix products' blocking could change with
        # the batch's width, which moves the last bit at most (1e-12 relative, 1e-18 absolute).
        np.testing.assert_allclose(both[s][0], a[s][0], rtol=1e-12, atol=1e-18, err_msg=s)
        np.testing.assert_allclose(both[s][1:], b[s], rtol=1e-12, atol=1e-18, err_msg=s)
    assert both.hold_start_s == contact.hold_start_s
    with pytest.raises(ParameterError, match="same duration"):
        simulate(tb, lam=np.array([4.0, 4.0]), scenario=[track, ContactScenario(duration_s=3.0)])
    with pytest.raises(ParameterError, match="one per run"):
        simulate(tb, lam=np.array([4.0, 4.0, 4.0]), scenario=[track, contact])


def test_criterion_catches_a_static_runaway_held_by_saturation(rng):
    """Cancelling a hand half as stiff as the user's over-predicts the master's static compliance: the
    loop is a static positive feedback, unstable above lambda_max = -1/L1(1) = 1.07
    (sysid.teleoperation.internal_loop, at DC). Above it the press force runs away until both motors
    saturate, and the run ends pressed and quiet: only the criterion's saturation clause tells it from a
    stable contact."""
    true = TB.master_model()
    soft = tustin_ba(replace(true, user_stiffness=true.user_stiffness / 2), TB.loop.rate_hz)
    comp = compensation_for("cancellation", TB.loop.rate_hz, cancel_ba=soft)
    lim = lambda_max(true, TB, compensation=comp)
    assert lim.frequency_hz == 0.0 and 1.0 < lim.lambda_max < 1.2
    tr = simulate(TB, lam=np.array([0.8, 1.5]), compensation=[comp, comp], rng=rng,
                  record=("slave_position_m", "feedback_force_n"))
    v = contact_stable(tr)
    assert v.stable[0] and v.saturated_share[0] == 0
    assert not v.stable[1]
    assert v.max_gap_m[1] < 0 and v.oscillation_rms_m[1] < 0.1 * 3e-6  # pressed and quiet ...
    assert v.saturated_share[1] == 1.0  # ... because the motor is pinned at its limit


def test_dominant_frequency_of_a_sine_on_a_trend():
    """A 37 Hz sine riding on a ramp over 0.75 s at 5 kHz (the criterion's window): the peak is
    the sine's bin, within the resolution fs/n = 1.33 Hz."""
    from sysid.teleoperation.criterion import dominant_frequency_hz

    t = np.arange(3750) / FS
    x = 1e-3 * t + 2e-6 * np.sin(2 * np.pi * 37.0 * t + 0.3)
    assert abs(dominant_frequency_hz(x, FS) - 37.0) <= FS / t.size
    assert np.isnan(dominant_frequency_hz(np.zeros(100), FS))


@pytest.mark.slow
def test_sweep_says_how_each_limit_is_reached(rng):
    """The standard loop fails as the linear analysis predicts, by an oscillation near the Nyquist
    crossing (73.9 Hz, by the structural mode); the cancellation of the true structural mode fails
    on the unilateral wall by the make-and-break bounce at the hand's few hertz (measured 16.0, stable
    in 8 strikes, failing at 16.3 by bouncing 8 mm at 5.4 Hz), which no linear loop shows: its Nyquist
    limit is 91, at 69 Hz."""
    cancel = tustin_ba(reduced_from_truth(TB.master_model()), FS)
    comps = {"standard": compensation_for("standard", FS),
             "cancellation": compensation_for("cancellation", FS, cancel_ba=cancel)}
    pred = {nm: lambda_max(TB.master_model(), TB, compensation=c) for nm, c in comps.items()}
    res = sweep(TB, comps, np.arange(4.0, 40.1, 2.0), rng=rng)
    std, can = res.failure["standard"], res.failure["cancellation"]
    assert abs(std.frequency_hz - pred["standard"].frequency_hz) <= 0.1 * pred["standard"].frequency_hz
    assert can.mode == "contact lost" and can.frequency_hz < 10.0
    assert can.max_gap_m > 50 * 20e-6  # millimetres off the wall, not a sub-tolerance jitter
    assert res.lambda_max["cancellation"] < 0.8 * pred["cancellation"].lambda_max
    assert pred["cancellation"].frequency_hz > 50.0  # the linear loop's crossing is at the structural mode


@pytest.mark.slow
def test_the_unilateral_limit_is_a_momentum_limit(rng):
    """The bounce that caps cancellation on the one-sided wall scales with the slave's mass, as the
    paper's momentum argument says, while the linear loop does not see it: a slave four times
    lighter on a wall four times softer (same contact mode, ke/ms, and damping ratio; ke >> kp keeps
    Fs/xc ~ kp) leaves the Nyquist limit within 3 % (measured 91.1 -> 90.6) and raises the simulated
    one (measured 16 -> 29)."""
    cancel = tustin_ba(reduced_from_truth(TB.master_model()), FS)
    comps = {"cancellation": compensation_for("cancellation", FS, cancel_ba=cancel)}
    light = replace(TB, slave=replace(TB.slave, mass=TB.slave.mass / 4),
                    environment=replace(TB.environment, stiffness=TB.environment.stiffness / 4,
                                        damping=TB.environment.damping / 4))
    grid = np.arange(10.0, 40.1, 2.0)
    heavy_sim = sweep(TB, comps, grid, rng=rng).lambda_max["cancellation"]
    light_sim = sweep(light, comps, grid, rng=np.random.default_rng(20261213)).lambda_max["cancellation"]
    heavy_pred = lambda_max(TB.master_model(), TB, compensation=comps["cancellation"]).lambda_max
    light_pred = lambda_max(light.master_model(), light, compensation=comps["cancellation"]).lambda_max
    assert abs(light_pred / heavy_pred - 1) < 0.03
    assert light_sim >= 1.3 * heavy_sim
    assert light_sim < light_pred  # still the bounce, not the linear loop


def test_cli_default_gains_are_the_papers_comparison_and_lambdas_sets_each(tmp_path):
    """Without a gain, Fig. 12's runs put the standard controller at its predicted limit rounded down
    (5.56 -> 5 on the default testbed) and cancellation at three times that; --lambdas sets each."""
    import json

    from click.testing import CliRunner

    from cli.main import cli

    out = tmp_path / "r.json"
    r = CliRunner().invoke(cli, ["run-controller", "--compensators", "standard,cancellation", "--duration", "0.3",
                                 "--json", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert d["lambdas"] == {"standard": 5.0, "cancellation": 15.0} and d["lambda"] is None
    assert "gains: standard 5, cancellation 15" in r.output
    from sysid.io.trace_file import read_trace

    trace = tmp_path / "t.h5"
    r = CliRunner().invoke(cli, ["run-controller", "--compensators", "standard,cancellation", "--duration", "0.3",
                                 "--lambdas", "standard=2,cancellation=7", "-o", str(trace)])
    assert r.exit_code == 0, r.output
    np.testing.assert_array_equal(read_trace(trace).lam, [2.0, 7.0])


@pytest.mark.slow
def test_with_a_communication_delay_the_predicted_limit_is_the_simulated_one():
    """On the two-sided wall (the linear loop's plant), the standard and the cancellation loop's largest
    stable gain with 0, 5, 10 and 20 ms each way, simulated (a geometric grid of 5 % steps, bisected
    to 2 %), is the Nyquist prediction with the delay within 20 %. The delay moves the crossing to
    low frequencies (4-5 Hz at 10-20 ms), where a gain just above the limit grows slowly; the runs last
    6 s, longer than the 16 periods of the crossing the sweep would lengthen them to. (Measured:
    standard 5.65/5.56, 4.37/4.31, 2.16/2.18, 1.14/1.18; cancellation 92.4/91.1, 4.21/4.16, 2.12/2.14,
    1.14/1.17: within 4 %.)"""
    from sysid.teleoperation.gain_sweep import delay_sweep

    cancel = tustin_ba(reduced_from_truth(TB.master_model()), FS)
    comps = {"standard": compensation_for("standard", FS),
             "cancellation": compensation_for("cancellation", FS, cancel_ba=cancel)}
    ds = delay_sweep(TB, comps, np.geomspace(0.8, 120.0, 90), [0, 25, 50, 100],
                     scenario=ContactScenario(start_gap_m=1e-6, duration_s=6.0),
                     options=SimulationOptions(bilateral=True))
    assert ds.delay_ms == (0.0, 5.0, 10.0, 20.0)
    for nm in comps:
        sim, pred = np.array(ds.lambda_max[nm]), np.array(ds.predicted[nm])
        np.testing.assert_allclose(sim, pred, rtol=0.2, err_msg=nm)
    assert ds.predicted["standard"][-1] < 0.25 * ds.predicted["standard"][0]  # the delay costs most of the gain
