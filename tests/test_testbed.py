"""The simulated testbed: exact ZOH behaviour, the physics of its modes, parameter-file validation."""

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.signal import cont2discrete, dlsim

from sysid.errors import InputError
from sysid.identification.excitation import SweepDesign, swept_sine
from sysid.io.testbed_file import load_testbed
from sysid.simulated_rig import simulate_master
from sysid.teleoperation.internal_loop import master_zoh_response
from sysid.testbed import DEFAULT_TESTBED, testbed_from_dict
from tests.conftest import DATA

FS = 5000.0


def _rel_rms(a, b):
    return np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2))


def test_ideal_recording_equals_exact_zoh_discretisation(rng):
    """With every non-ideality off, the recorded position is the exact ZOH response of the 4th-order
    model (reference: scipy's cont2discrete + dlsim, an independent implementation)."""
    tb = DEFAULT_TESTBED.ideal()
    force = swept_sine(SweepDesign()).force_n + 0.3 * rng.standard_normal(15000)
    x = simulate_master(tb, force, FS)
    A, B, C, D = tb.master_model().state_space()
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B[:, :1], C, D[:, :1]), 1 / FS, method="zoh")
    _, y, _ = dlsim((Ad, Bd, Cd, Dd, 1 / FS), force)
    assert _rel_rms(x, y[:, 0]) < 1e-6  # the required bound; round-off alone is ~1e-12
    assert x[0] == 0.0  # position k is sampled before force k acts: the master starts at rest


def test_nonlinear_integrator_matches_exact_solution_when_nonlinearities_vanish():
    """The RK4 path (used with friction or backlash) converges to the exact ZOH solution: with a
    negligible backlash it must agree to RK4 accuracy (h = 20 us, error ~ (w h)^4)."""
    tb = DEFAULT_TESTBED.ideal()
    tb_nl = replace(tb, master=replace(tb.master, backlash=1e-15))
    force = swept_sine(SweepDesign(duration_s=1.0)).force_n
    exact = simulate_master(tb, force, FS)
    rk4 = simulate_master(tb_nl, force, FS)
    assert _rel_rms(rk4, exact) < 1e-6


def test_backlash_and_friction_change_the_response():
    tb = DEFAULT_TESTBED.ideal()
    force = swept_sine(SweepDesign(duration_s=1.0)).force_n
    lin = simulate_master(tb, force, FS)
    bl = simulate_master(replace(tb, master=replace(tb.master, backlash=2e-5, coulomb_friction=0.05)), force, FS)
    assert _rel_rms(bl, lin) > 0.01


def test_plain_dft_ratio_with_settling_tail_matches_analytic_response():
    """A noise-free record with a tail long enough for the hand mode to decay (time constant
    1/(zeta w) = 0.15 s; 2 s gives e^-13) is effectively periodic, so DFT(x)/DFT(F) is exact."""
    tb = DEFAULT_TESTBED.ideal()
    design = SweepDesign(tail_s=2.0)
    exc = swept_sine(design)
    x = simulate_master(tb, exc.force_n, FS)
    f = np.fft.rfftfreq(x.size, 1 / FS)
    H = np.fft.rfft(x) / np.fft.rfft(exc.force_n)
    band = (f >= 1) & (f <= 150)
    # The sampled system's analytic response is the ZOH transfer function at exp(j w T)...
    truth_zoh = master_zoh_response(tb.master_model(), f[band], FS)
    np.testing.assert_allclose(H[band], truth_zoh, rtol=0.02)
    # ...whose magnitude is the continuous model's to within the hold's sinc (< 0.4 % at 150 Hz).
    truth_c = tb.master_model().response(f[band])
    np.testing.assert_allclose(np.abs(H[band]), np.abs(truth_c), rtol=0.02)


def test_default_modes_match_the_paper():
    modes = DEFAULT_TESTBED.master_model().modes()
    assert len(modes) == 2
    assert 2.5 < modes[0].frequency_hz < 3.5  # paper: biomechanical resonance at 3 Hz
    assert 65 < modes[1].frequency_hz < 80  # paper: structural resonance at 70 Hz
    # Analytic two-mass approximations (data/README.md).
    m = DEFAULT_TESTBED.master_model()
    f_hand = np.sqrt(m.user_stiffness / (m.motor_mass + m.handle_mass)) / (2 * np.pi)
    f_struct = np.sqrt(m.transmission_stiffness * (1 / m.motor_mass + 1 / m.handle_mass)) / (2 * np.pi)
    assert modes[0].frequency_hz == pytest.approx(f_hand, rel=0.02)
    assert modes[1].frequency_hz == pytest.approx(f_struct, rel=0.02)


def test_recording_is_deterministic_for_a_seed():
    force = swept_sine(SweepDesign(duration_s=0.5)).force_n
    a = simulate_master(DEFAULT_TESTBED, force, FS, rng=np.random.default_rng(3))
    b = simulate_master(DEFAULT_TESTBED, force, FS, rng=np.random.default_rng(3))
    c = simulate_master(DEFAULT_TESTBED, force, FS, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_encoder_quantisation():
    force = swept_sine(SweepDesign(duration_s=0.5)).force_n
    x = simulate_master(DEFAULT_TESTBED, force, FS, rng=np.random.default_rng(0))
    counts = x / DEFAULT_TESTBED.master.encoder_resolution
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)


def test_bundled_file_equals_defaults():
    assert load_testbed(DATA / "testbed.json") == replace(DEFAULT_TESTBED, name="default")
    assert load_testbed(None) is DEFAULT_TESTBED


def _tb_dict():
    return json.loads(json.dumps(DEFAULT_TESTBED.to_dict()))


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (lambda d: d.pop("slave"), "missing section 'slave'"),
        (lambda d: d["master"].pop("motor_mass"), "missing parameter master.motor_mass"),
        (lambda d: d["master"].__setitem__("motor_mass", -1.0), "master.motor_mass = -1.0 must be positive"),
        (lambda d: d["user"].__setitem__("stiffness", 0), "user.stiffness = 0 must be positive"),
        (lambda d: d["master"].__setitem__("backlash", -1e-6), "must not be negative"),
        (lambda d: d["slave"].__setitem__("kp", "stiff"), "slave.kp = 'stiff' is not a number"),
        (lambda d: d["loop"].__setitem__("delay_samples", 1.5), "whole number of samples"),
        (lambda d: d.__setitem__("schema", "other"), "schema is 'other'"),
    ],
)
def test_testbed_validation(mutate, fragment):
    d = _tb_dict()
    mutate(d)
    with pytest.raises(InputError) as info:
        testbed_from_dict(d, source="tb.json")
    assert fragment in str(info.value) and "tb.json" in str(info.value)


def test_testbed_file_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_testbed(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_testbed(bad)
    bad.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError):
        load_testbed(bad)
    d = _tb_dict()
    d["environment"]["position"] = -0.02  # the wall may sit on either side of the origin
    assert testbed_from_dict(d).environment.position == -0.02


def test_huge_testbed_file_is_refused_before_parsing(tmp_path):
    big = tmp_path / "big.json"
    big.write_text('{"pad": "' + "x" * (2 << 20) + '"}')
    with pytest.raises(InputError, match="too large for a testbed file"):
        load_testbed(big)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(InputError):
        load_testbed(deep)


# ------------------------------------------------------------------ the drive and sensor sections

CHAIN = {"drive": {"pole_hz": 300.0, "gain": 0.95, "saturation": 8.0},
         "sensor": {"output_kind": "velocity", "latency_s": 1.2e-3, "highpass_hz": 0.5, "highpass_order": 1,
                    "lowpass_hz": 2000.0, "lowpass_order": 2, "gain": 1.0, "noise": 2e-5}}


def test_testbed_without_chain_sections_is_unchanged():
    d = DEFAULT_TESTBED.to_dict()
    assert "drive" not in d and "sensor" not in d
    assert not DEFAULT_TESTBED.has_chain
    assert DEFAULT_TESTBED.command_limit() == (20.0, "master.force_limit")
    assert json.loads((DATA / "testbed.json").read_text()) == d | {"name": "default"}


def test_chain_sections_round_trip_and_give_the_rig():
    from sysid.simulated_rig import rig_from_testbed

    d = _tb_dict() | CHAIN
    tb = testbed_from_dict(d, source="tb.json")
    assert tb.has_chain and tb.command_limit() == (8.0, "drive.saturation")
    assert tb.to_dict() == d | {"name": tb.name}  # absent keys (resolution) stay absent
    assert testbed_from_dict(tb.to_dict()) == tb
    rig = rig_from_testbed(tb)
    assert (rig.drive_pole_hz, rig.drive_gain, rig.force_limit_n) == (300.0, 0.95, 8.0)
    assert (rig.output_kind, rig.latency_s, rig.highpass_hz, rig.lowpass_hz, rig.noise_rms) == \
        ("velocity", 1.2e-3, 0.5, 2000.0, 2e-5)
    assert rig.resolution == 0.0  # a velocity sensor is not the encoder
    assert rig.actuator_noise_n == DEFAULT_TESTBED.master.actuator_noise and rig.drift_m == DEFAULT_TESTBED.user.drift
    ideal = rig_from_testbed(tb.ideal())
    assert ideal.noise_rms == 0.0 and ideal.drift_m == 0.0 and ideal.latency_s == 1.2e-3
    position = testbed_from_dict(_tb_dict() | {"sensor": {"latency_s": 2e-4}})
    assert rig_from_testbed(position).resolution == DEFAULT_TESTBED.master.encoder_resolution
    assert position.drive is None and position.command_limit() == (20.0, "master.force_limit")


def test_rig_of_a_testbed_without_chain_is_simulate_master():
    """The bundled testbed's rig is the master the recorder always played (noise-free: the two
    readouts of the same exact ZOH state agree to rounding)."""
    from sysid.simulated_rig import rig_from_testbed, simulate_rig

    tb = DEFAULT_TESTBED.ideal()
    force = swept_sine(SweepDesign(duration_s=1.0)).force_n
    expected = simulate_master(tb, force, FS)
    np.testing.assert_allclose(simulate_rig(rig_from_testbed(tb), force, FS), expected, rtol=0,
                               atol=1e-10 * np.max(np.abs(expected)))


@pytest.mark.parametrize(
    "section, key, value, fragment",
    [
        ("drive", "pole_hz", -1.0, "drive.pole_hz = -1.0 must be positive"),
        ("drive", "gain", 0, "drive.gain = 0 must be positive"),
        ("drive", "saturation", "high", "drive.saturation = 'high' is not a number"),
        ("drive", "pole", 300.0, "drive.pole is not a parameter of drive (pole_hz, gain, saturation)"),
        ("sensor", "output_kind", "speed",
         "sensor.output_kind = 'speed' is not one of position, velocity, acceleration"),
        ("sensor", "latency_s", -1e-3, "sensor.latency_s = -0.001 must not be negative"),
        ("sensor", "latency_s", 1.5, "sensor.latency_s = 1.5 exceeds 1 s"),
        ("sensor", "latency", 1e-3, "sensor.latency is not a parameter of sensor (output_kind, latency_s, gain, "
                                    "highpass_hz, highpass_order, lowpass_hz, lowpass_order, noise, resolution)"),
        ("sensor", "highpass_order", 3, "sensor.highpass_order = 3 must be one of 1, 2"),
        ("sensor", "lowpass_order", 2.5, "sensor.lowpass_order = 2.5 must be one of 1, 2, 3, 4, 5, 6, 7, 8"),
        ("sensor", "highpass_hz", 5000.0, "sensor.highpass_hz = 5000.0 must be below sensor.lowpass_hz = 2000.0"),
        ("sensor", "noise", float("inf"), "sensor.noise = inf is not finite"),
        ("sensor", "gain", True, "sensor.gain = True is not a number"),
    ],
)
def test_chain_section_validation(section, key, value, fragment):
    d = _tb_dict() | json.loads(json.dumps(CHAIN))
    d[section][key] = value
    with pytest.raises(InputError) as info:
        testbed_from_dict(d, source="tb.json")
    assert str(info.value) == f"tb.json: {fragment}"


def test_chain_section_must_be_an_object_and_null_means_absent():
    with pytest.raises(InputError, match="tb.json: section 'sensor' must be a JSON object"):
        testbed_from_dict(_tb_dict() | {"sensor": [1, 2]}, source="tb.json")
    tb = testbed_from_dict(_tb_dict() | {"drive": {"pole_hz": None, "saturation": 5.0}})
    assert tb.drive is not None and tb.drive.pole_hz is None and tb.drive.saturation == 5.0


def test_a_rigid_master_is_one_mass_held_by_the_hand(tmp_path):
    """transmission_stiffness and transmission_damping null: the motor and handle are one mass, held
    by the hand's spring and damper, so the master model is 1/(m s^2 + b s + k) and its simulated
    response is that transfer function's exact ZOH response."""
    from sysid.models import ReducedModel
    from sysid.sampled import tf_zoh_response

    d = DEFAULT_TESTBED.to_dict()
    d["master"].update(transmission_stiffness=None, transmission_damping=None, handle_mass=0.0)
    path = tmp_path / "rigid.json"
    path.write_text(json.dumps(d))
    tb = load_testbed(path)
    m, user = DEFAULT_TESTBED.master.motor_mass + DEFAULT_TESTBED.user.mass, DEFAULT_TESTBED.user
    assert tb.rigid and tb.master_model() == ReducedModel(m, user.damping, user.stiffness)
    assert load_testbed(path) == testbed_from_dict(tb.to_dict())  # written back with its nulls
    f = np.array([1.0, 3.0, 30.0])
    np.testing.assert_allclose(master_zoh_response(tb.master_model(), f, FS),
                               tf_zoh_response(*tb.master_model().tf(), f, FS), rtol=1e-9)
    for change, fragment in (({"transmission_damping": 2.0}, "is null but not the other"),
                             ({"backlash": 1e-5}, r"a rigid master \(transmission null\) has no backlash")):
        bad = json.loads(json.dumps(d))
        bad["master"].update(change)
        with pytest.raises(InputError, match=fragment):
            testbed_from_dict(bad)


def test_a_loop_file_need_not_state_the_sensor_noise_or_the_walls_position(tmp_path):
    """A loop file that states the loop's physics (slave mass and PD gains, wall stiffness and damping,
    rate and delay) is a loop: the simulator's force-sensor noise and the wall's position are 0."""
    from sysid.io.testbed_file import load_loop

    path = tmp_path / "loop.json"
    path.write_text(json.dumps({"slave": {"mass": 0.2, "kp": 200.0, "kd": 0.2},
                                "environment": {"stiffness": 20000.0, "damping": 10.0},
                                "loop": {"rate_hz": 4000.0, "delay_samples": 2}}))
    loop = load_loop(path).testbed
    assert (loop.slave.mass, loop.slave.kp, loop.slave.kd, loop.slave.force_sensor_noise) == (0.2, 200.0, 0.2, 0.0)
    assert (loop.environment.stiffness, loop.environment.damping, loop.environment.position) == (20000.0, 10.0, 0.0)
    assert (loop.loop.rate_hz, loop.loop.delay_samples, loop.loop.comm_delay_samples) == (4000.0, 2, 0)
