"""A testbed of the user's own device: fit -> `teleid testbed` -> `teleid run-controller` predicts and
simulates that device, not the bundled 72 Hz master; a filter from another device is warned about."""

import json
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.chain import Chain, Delay, DrivePole
from sysid.identification.excitation import SweepDesign, swept_sine
from sysid.io.logs import write_log
from sysid.io.testbed_file import load_testbed, write_testbed
from sysid.models import ReducedModel
from sysid.simulated_rig import simulate_master
from sysid.teleoperation.device_testbed import filter_device_mismatch, simulation_notes, testbed_from_model
from sysid.teleoperation.internal_loop import lambda_max
from sysid.testbed import BUNDLED_TESTBEDS, DriveParams
from sysid.testbed import DEFAULT_TESTBED as D
from tests.conftest import DATA, chain_of

# Three devices of different modes beside the bundled one (structural 72 Hz, hand 3 Hz), all with
# the bundled slave, wall and loop.
DEVICES = {
    "stiff-cable": replace(D, name="stiff-cable", master=replace(D.master, transmission_stiffness=42000.0)),
    "soft-cable": replace(D, name="soft-cable", master=replace(D.master, transmission_stiffness=8000.0,
                                                                handle_mass=0.1)),
    "heavy-motor": replace(D, name="heavy-motor",
                           master=replace(D.master, motor_mass=0.3, transmission_stiffness=30000.0),
                           user=replace(D.user, stiffness=400.0, damping=8.0)),
}


def run(*args):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def test_the_testbed_of_a_fitted_model_is_that_model_with_the_loops_slave_and_wall():
    fitted = replace(D.master_model(), motor_mass=0.2, transmission_stiffness=30000.0)
    loop = replace(D, slave=replace(D.slave, mass=0.05), loop=replace(D.loop, rate_hz=8000.0))
    tb = testbed_from_model(fitted, loop, chain=Chain((DrivePole(300.0), Delay(1e-3))))
    assert tb.master_model() == fitted  # the masses line up: handle_mass includes the hand, user.mass = 0
    assert tb.master.handle_mass == fitted.handle_mass and tb.user.mass == 0.0
    assert (tb.slave, tb.environment, tb.loop) == (loop.slave, loop.environment, loop.loop)
    assert tb.drive.pole_hz == 300.0 and tb.sensor.latency_s == 1e-3
    assert tb.drive_chain() == Chain((DrivePole(300.0), Delay(1e-3)))
    assert simulation_notes(tb) == []  # the delay and the pole are simulated and predicted
    assert "drive gain of 2" in simulation_notes(replace(tb, drive=DriveParams(pole_hz=300.0, gain=2.0)))[0]


def test_a_filter_from_another_device_is_named():
    own = ReducedModel.from_resonance(D.master.motor_mass, D.master_model().resonances_hz()[-1], 0.05)
    assert filter_device_mismatch(own, D) is None
    other = ReducedModel.from_resonance(0.12, 110.0, 0.05)
    assert "fitted on another device" in filter_device_mismatch(other, D)


@pytest.fixture(scope="module")
def paper_sweep():
    return swept_sine(SweepDesign())


@pytest.mark.slow
@pytest.mark.parametrize("name", list(DEVICES))
def test_fit_testbed_run_controller_predicts_and_simulates_the_users_device(tmp_path, name, paper_sweep):
    """Issue 12: the standard controller's predicted limit on the fitted device is within 15 % of the
    limit computed on the true device with the same loop, the simulated one within 20 % of the
    simulation of the true device.

    The simulations use the wall that also pulls (--wall bilateral), the plant whose limit is the
    loop's. On the one-sided wall the first failure is a bounce whose threshold is ragged for the
    soft-cable device: stable and unstable gains alternate from lambda ~ 5 and the first unstable
    one moves with the noise seed on the true device itself (4.5 with seed 1, 5.5 with seed 2;
    7.5 on the fitted device), so no 20 % agreement can be asked of it there.
    """
    true = DEVICES[name]
    rng = np.random.default_rng(7)
    F = paper_sweep.force_n
    trials = {f"t{i}": (F, simulate_master(true, F, paper_sweep.sample_rate_hz, rng=rng)) for i in range(3)}
    log, model, fitted_tb, true_tb = (tmp_path / n for n in ("log.h5", "model.json", "fitted.json", "true.json"))
    write_log(log, trials, sample_rate_hz=paper_sweep.sample_rate_hz)
    run("fit", log, "-o", model)
    res = run("testbed", model, "-o", fitted_tb, "--loop", "default")
    assert "Wrote" in res.output
    write_testbed(true_tb, true)
    sweeps = {}
    for which, path in (("fitted", fitted_tb), ("true", true_tb)):
        out = tmp_path / f"{which}-sweep.json"
        run("run-controller", "--testbed", path, "--compensators", "standard", "--sweep", "1:30:0.5", "--json", out,
            "--wall", "bilateral")
        sweeps[which] = json.loads(out.read_text())
    truth = lambda_max(true.master_model(), true).lambda_max
    predicted = sweeps["fitted"]["predicted_lambda_max"]["standard"]
    assert abs(predicted / truth - 1) <= 0.15, (predicted, truth)
    sim_fit, sim_true = sweeps["fitted"]["lambda_max"]["standard"], sweeps["true"]["lambda_max"]["standard"]
    assert sim_fit is not None and sim_true is not None
    assert abs(sim_fit / sim_true - 1) <= 0.20, (sim_fit, sim_true)
    # Not the bundled master's figures: the device's own.
    assert abs(predicted / lambda_max(D.master_model(), D).lambda_max - 1) > 0.5
    print(f"{name}: predicted {predicted:.3g} (true {truth:.3g}), simulated {sim_fit:g} (true device {sim_true:g})")


def test_run_controller_warns_when_the_filter_was_fitted_on_another_device(tmp_path):
    from sysid.cancellation.filter_design import discretize_reduced
    from sysid.io.filter_file import write_filter

    filt = tmp_path / "f.json"
    write_filter(filt, discretize_reduced(ReducedModel.from_resonance(0.12, 110.0, 0.05), 5000.0))
    res = CliRunner().invoke(cli, ["run-controller", "--filter", str(filt), "--compensators", "standard,cancellation",
                                   "--lambda", "2", "--duration", "0.2", "--json", str(tmp_path / "r.json")])
    assert res.exit_code == 0, res.output
    assert "warning: " in res.output and "fitted on another device" in res.output
    assert any("another device" in w for w in json.loads((tmp_path / "r.json").read_text())["warnings"])
    fitted = tmp_path / "tb.json"
    write_testbed(fitted, DEVICES["stiff-cable"])
    res = CliRunner().invoke(cli, ["run-controller", "--testbed", str(fitted), "--filter", str(filt),
                                   "--compensators", "cancellation", "--lambda", "2", "--duration", "0.2"])
    assert res.exit_code == 0 and "another device" not in res.output  # 110 Hz: that device's own mode
    assert load_testbed(fitted) == DEVICES["stiff-cable"]


@pytest.mark.slow
def test_fit_testbed_run_controller_on_a_device_behind_a_latency_and_a_drive_pole(tmp_path):
    """data/realistic-rig.h5 (the bundled master behind a 400 Hz drive pole and 1.2 ms of latency):
    the fitted testbed carries both, and run-controller predicts and simulates them (bilateral wall),
    its default cancellation filter (the true structural mode) through the same chain.

    The true device is data/testbed-realistic.json without its 5 N drive saturation (the fitted
    testbed has the loop file's 20 N), so that both loops are the same linear loop.
    """
    from sysid.io.model_file import load_model
    from sysid.teleoperation.compensators import Compensation

    model, fitted_tb, true_tb = tmp_path / "model.json", tmp_path / "fitted.json", tmp_path / "true.json"
    run("fit", DATA / "realistic-rig.h5", "-o", model)
    res = run("testbed", model, "-o", fitted_tb, "--loop", "default")
    assert "warning" not in res.output, res.output
    fitted = load_testbed(fitted_tb)
    assert fitted.drive_chain().delay_s > 1e-3 and fitted.drive_chain().get(DrivePole) is not None
    true = replace(BUNDLED_TESTBEDS["realistic"], drive=DriveParams(pole_hz=400.0))
    write_testbed(true_tb, true)
    sweeps = {}
    for which, tb in (("fitted", fitted_tb), ("true", true_tb)):
        out = tmp_path / f"{which}-sweep.json"
        res = run("run-controller", "--testbed", tb, "--compensators", "standard,cancellation",
                  "--sweep", "1:40:0.5", "--json", out, "--wall", "bilateral", "--duration", "3")
        assert "do not model" not in res.output, res.output
        sweeps[which] = json.loads(out.read_text())
    predicted, simulated = sweeps["fitted"]["predicted_lambda_max"], sweeps["fitted"]["lambda_max"]
    # The prediction sees the chain: the fitted device's standard limit is the true chained device's
    # within 15 % (the tolerance of the devices without a chain above), and below the bare master's
    # (5.56): the latency and the pole take phase at the structural mode.
    truth = lambda_max(true.master_model(), true).lambda_max
    assert abs(predicted["standard"] / truth - 1) <= 0.15, (predicted, truth)
    assert predicted["standard"] < 0.9 * lambda_max(D.master_model(), D).lambda_max
    # Simulation and prediction of the chained loop agree within 20 % (as on the bundled testbed,
    # test_simulate.py: a finite run needs a margin to see a slow growth near the limit; the
    # cancellation's limiting mode is near 15 Hz, so the runs last 3 s), and the simulated fitted
    # device is the simulated true one within 20 %.
    for name in ("standard", "cancellation"):
        assert abs(simulated[name] / predicted[name] - 1) <= 0.20, (name, simulated, predicted)
        assert abs(simulated[name] / sweeps["true"]["lambda_max"][name] - 1) <= 0.20, (name, sweeps)
    # The fitted model's filter with the fitted delay cancels the master that has it: it keeps more
    # of the gain than the same filter without the delay (export --without-delay). Measured 26.3
    # against 22.3 (the sign-safe fit by consequence; with Re(Ghat/Gf) <= 0.9 everywhere the margin
    # was above 1.2).
    mf = load_model(model)
    fs = fitted.loop.rate_hz
    limits = {keep: lambda_max(fitted.master_model(), fitted, compensation=Compensation(
        cancel_ba=mf.full_chain.filter(mf.reduced, fs, include_delay=keep, method="zoh").ba
    )).lambda_max for keep in (True, False)}
    assert limits[True] > 1.1 * limits[False], limits
    print(f"chained: predicted {predicted}, simulated {simulated}; the fitted filter with and without "
          f"its delay: {limits}")


def test_without_delay_leaves_the_fitted_latency_out_of_the_device(tmp_path):
    """A latency of the identification's own sensor is not in the loop: --without-delay keeps the
    drive pole and drops the delay, and says so."""
    from sysid.io.model_file import model_dict

    chain = Chain((DrivePole(400.0), Delay(1.2e-3)))
    model = tmp_path / "m.json"
    d = model_dict(D.master_model(), None, sample_rate_hz=5000.0, full_chain=chain)
    d["full"]["quality"] = {"verdict": "good", "reason": "made by hand"}
    model.write_text(json.dumps(d))
    for flag, delay_s in (((), 1.2e-3), (("--without-delay",), 0.0)):
        out = tmp_path / f"tb{len(flag)}.json"
        res = run("testbed", model, "-o", out, *flag)
        tb = load_testbed(out)
        assert tb.drive_chain() == chain_of(delay_s=delay_s, drive_pole_hz=400.0)
        assert json.loads(out.read_text())["source"]["include_delay"] is (not flag)
        assert ("delay left out (--without-delay)" in res.output) is bool(flag)


# A device with one mode behind a latency and a drive pole, as `teleid fit` would find it when its
# data do not support the two-mass structure: 0.3 kg at 85 Hz, damping ratio 0.03.
ONE_MASS = ReducedModel.from_resonance(0.3, 85.0, 0.03)
ONE_MASS_CHAIN = Chain((DrivePole(600.0), Delay(0.4e-3)))


def test_a_reduced_only_model_gives_a_one_mass_testbed_whose_standard_limit_is_predicted(tmp_path):
    """MODEL.json with "full": null and the reduced model with its chain: `teleid testbed` says the
    two-mass structure was not supported and writes the device as one mass-spring-damper behind its
    chain, and `run-controller --testbed` predicts that device's standard limit within 15 % of the
    one it simulates (the two-sided wall: the linear loop's plant; measured 11.71 against 12.25)."""
    from sysid.io.model_file import model_dict

    model, tb_path, out = tmp_path / "model.json", tmp_path / "one-mass.json", tmp_path / "sweep.json"
    model.write_text(json.dumps(model_dict(None, ONE_MASS, sample_rate_hz=5000.0, reduced_chain=ONE_MASS_CHAIN,
                                           reduced_verdict="good")))
    res = run("testbed", model, "-o", tb_path, "--loop", "default")
    assert "the two-mass structure was not supported" in res.output and "one mass" in res.output
    tb = load_testbed(tb_path)
    assert tb.rigid and tb.master_model() == ONE_MASS and tb.drive_chain() == ONE_MASS_CHAIN
    assert (tb.slave, tb.environment, tb.loop) == (D.slave, D.environment, D.loop)
    # The one mass's spring ties it to the hand's path (sysid.testbed): a 2 mm press asks the motor
    # lambda kp 2 mm (5 N at lambda 17), not the 20 mm default's 50 N beyond its 20 N limit.
    run("run-controller", "--testbed", tb_path, "--compensators", "standard", "--sweep", "6:18:0.25",
        "--wall", "bilateral", "--press-depth", "0.002", "--json", out)
    d = json.loads(out.read_text())
    predicted, simulated = d["predicted_lambda_max"]["standard"], d["lambda_max"]["standard"]
    assert predicted == pytest.approx(lambda_max(ONE_MASS, tb).lambda_max)
    assert abs(predicted / simulated - 1) <= 0.15, (predicted, simulated)
    # not the bundled master's limit: the one-mass device's own
    assert abs(predicted / lambda_max(D.master_model(), D).lambda_max - 1) > 0.15


def test_a_reduced_only_model_with_a_poor_verdict_needs_accept_poor(tmp_path):
    from sysid.io.model_file import model_dict

    model = tmp_path / "model.json"
    model.write_text(json.dumps(model_dict(None, ONE_MASS, sample_rate_hz=5000.0, reduced_verdict="poor")))
    res = CliRunner().invoke(cli, ["testbed", str(model), "-o", str(tmp_path / "tb.json")])
    assert res.exit_code == 1 and "the reduced model has quality.verdict 'poor'" in res.output
    res = run("testbed", model, "-o", tmp_path / "tb.json", "--accept-poor")
    assert "used because of --accept-poor" in res.output


def test_the_one_mass_loop_a_verify_would_predict():
    """The contact loop's limit with a master of one mode behind its delay and drive pole (what
    `verify --loop` computes for a reduced-only model): contact_loop_response of the testbed
    testbed_from_model makes, against the same loop built from the master's exact sampled transfer
    function e^{-s tau} D(s) / (m s^2 + b s + k) (sysid.sampled.zoh_response, independently of the
    state-space route the simulator takes)."""
    from sysid.sampled import z_at, zoh_response
    from sysid.teleoperation.internal_loop import contact_loop_response, default_grid, slave_contact_response

    tb = testbed_from_model(ONE_MASS, D, chain=ONE_MASS_CHAIN)
    f = default_grid(tb.loop.rate_hz, n=2000)[1:-1]
    L = contact_loop_response(tb.master_model(), tb, f)
    Gf = zoh_response(*ONE_MASS_CHAIN.tf(ONE_MASS, sensor=False), f, 5000.0, delay_s=ONE_MASS_CHAIN.delay_s)
    expected = Gf * z_at(f, 5000.0) ** -tb.loop.delay_samples * slave_contact_response(tb.slave, tb.environment,
                                                                                        tb.loop, f)
    # 1e-8: the modified z-transform's residues against the ZOH matrices (1e-10 in practice)
    np.testing.assert_allclose(L, expected, rtol=1e-8)
    bare = testbed_from_model(ONE_MASS, D)  # the chain is in the loop: it moves the limit (5.72 -> 5.86)
    assert abs(lambda_max(tb.master_model(), tb).lambda_max / lambda_max(ONE_MASS, bare).lambda_max - 1) > 0.01
