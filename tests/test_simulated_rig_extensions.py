"""The simulated rig's options for what a model leaves out, against analytic answers: a hardening
spring (the static balance k x + k3 x^3 = F), Coulomb friction on a single mode (a free vibration
loses 4 Fc / k per cycle), a parallel mode (superposition), a drive roll-off (the product transfer
function), and the generators that use them."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.signal import find_peaks

from sysid.errors import ParameterError
from sysid.models import FullModel, ReducedModel
from sysid.sampled import tf_zoh_response
from sysid.simulated_rig import (
    Rig,
    random_actuator_rig,
    random_rig,
    rig_response,
    second_mode,
    simulate_rig,
    with_unmodelled_dynamics,
)
from sysid.simulated_rig._substeps import spring_stretch, substeps_for
from sysid.testbed import DEFAULT_TESTBED

MASTER = DEFAULT_TESTBED.master_model()  # 3 Hz and 72 Hz modes
FAST = ReducedModel.from_resonance(0.02, 400.0, 0.05)  # at 5 kHz: 4 substeps for a hardening spring


def test_a_vanishing_nonlinearity_is_the_linear_chain_in_substeps():
    """The substepped path runs the same chain at q fs with the command held for q substeps and keeps
    every q-th sample: with k3 = 1e-300 (q = 4 here) it is the linear path up to rounding, through a
    drive pole and roll-off, a fractional latency, an AC-coupled, rolled-off accelerometer. 1e-8 of
    the largest output: the linear path itself run at 4 fs differs from it by 8e-10 (the modal
    form's rounding with the roll-off's pair; 1e-13 without it)."""
    rig = Rig(plant=FAST, drive_pole_hz=900.0, drive_rolloff_hz=1500.0, latency_s=0.37e-3, output_kind="acceleration",
              highpass_hz=10.0, highpass_order=2, lowpass_hz=2000.0, parallel_modes=(second_mode(FAST, 3000.0, 0.02,
                                                                                                  at_hz=1600.0,
                                                                                                  level_db=-30.0),))
    u = np.random.default_rng(3).standard_normal((2, 3000))
    tiny = replace(rig, cubic_stiffness_n_per_m3=1e-300)
    assert tiny.substepped and substeps_for(tiny, 5000.0) == 4
    linear = simulate_rig(rig, u, 5000.0)
    np.testing.assert_allclose(simulate_rig(tiny, u, 5000.0), linear, rtol=0, atol=1e-8 * np.max(np.abs(linear)))


STIFF_HAND = FullModel(0.12, 0.08, 18_000.0, 90.0, 2000.0, 40.0)  # both modes heavily damped: at rest in 0.5 s


@pytest.mark.parametrize("plant", [ReducedModel.from_resonance(0.05, 100.0, 1.0), STIFF_HAND],
                         ids=["single", "two-mass"])
def test_a_hardening_spring_settles_where_the_forces_balance(plant):
    """A constant force F held until the device is at rest: a single mode stands at the real root of
    k x + k3 x^3 = F; a two-mass master's hand spring carries F (xh = F / ku) and its transmission
    stretches by the root d of km d + k3 d^3 = F, xm = xh + d. The exponential Euler step's fixed
    point is the continuous one (the held force is constant there), so only the settling and the
    rounding are left: 1e-8."""
    k = plant.stiffness if isinstance(plant, ReducedModel) else plant.transmission_stiffness
    F, d_lin = 30.0, 30.0 / k
    k3 = k / d_lin**2  # the cubic force as large as the linear one at the linear stretch
    fs, n = 5000.0, 3000
    y = simulate_rig(Rig(plant=plant, cubic_stiffness_n_per_m3=k3), np.full(n, F), fs)
    roots = np.roots([k3, 0.0, k, -F])
    d = float(roots[np.abs(roots.imag) < 1e-12].real[0])
    x = d if isinstance(plant, ReducedModel) else d + F / plant.user_stiffness
    assert d < 0.7 * d_lin  # the spring did harden
    assert y[-1] == pytest.approx(x, rel=1e-8)


def test_coulomb_friction_takes_four_fc_over_k_from_each_cycle():
    """An undamped single mode set ringing by a short push, with Coulomb friction Fc: each half cycle
    is a free vibration about the offset +-Fc/k, so successive peaks fall by 4 Fc / k (the
    regularisation tanh(v / 1e-4 m/s) acts only near the turning points, for 1e-4 of the cycle)."""
    mode, fc = ReducedModel(0.05, 0.0, 0.05 * (2 * np.pi * 20.0) ** 2), 0.05
    u = np.zeros(2500)
    u[:5] = 200.0
    y = simulate_rig(Rig(plant=mode, coulomb_friction_n=fc), u, 5000.0)
    peaks = y[find_peaks(y)[0]][:8]
    np.testing.assert_allclose(-np.diff(peaks), 4 * fc / mode.stiffness, rtol=1e-3)


def test_a_parallel_mode_adds_its_response():
    """Superposition: the device with a parallel mode, behind its drive and seen by its sensor, is the
    sum of the chain around each mode alone (the exact sampled responses, 1e-10); and a multisine
    in steady state (its simulated DFT ratio) is that response (1e-7: after 2 s the hand's 3 Hz
    mode leaves 1e-8 of a transient at the lowest bins)."""
    extra = ReducedModel.from_resonance(0.3, 900.0, 0.02)
    chain = {"drive_pole_hz": 400.0, "latency_s": 0.8e-3, "output_kind": "velocity", "highpass_hz": 5.0}
    both = Rig(plant=MASTER, parallel_modes=(extra,), **chain)
    f = np.geomspace(1.0, 2400.0, 300)
    expected = rig_response(Rig(plant=MASTER, **chain), f, 5000.0) + rig_response(Rig(plant=extra, **chain), f, 5000.0)
    np.testing.assert_allclose(rig_response(both, f, 5000.0), expected, rtol=1e-10)
    fs, period = 5000.0, 5000
    bins = np.arange(40, 2000, 37)
    rng = np.random.default_rng(4)
    u = np.tile(np.sum(np.cos(2 * np.pi * np.outer(bins, np.arange(period)) / period
                              + rng.uniform(0, 2 * np.pi, (bins.size, 1))), axis=0), 3)
    y = simulate_rig(replace(both, highpass_hz=None), u, fs)
    H = np.fft.rfft(y[-period:])[bins] / np.fft.rfft(u[-period:])[bins]
    np.testing.assert_allclose(H, rig_response(replace(both, highpass_hz=None), bins * fs / period, fs), rtol=1e-7)


def test_a_drive_rolloff_is_the_second_order_low_pass():
    """Independent route: the partial-fraction ZOH of g p/(s + p) w^2/(s^2 + 2 zeta w s + w^2) Gf(s)
    (sysid.sampled.tf_zoh_response), as for the drive pole alone (test_simulated_rig): 1e-8, and
    1e-14 of the largest response near Nyquist, where the roll-off takes |H| to 1e-7 of it and the
    partial fractions' terms cancel."""
    fs, p, w, z = 5000.0, 2 * np.pi * 400.0, 2 * np.pi * 600.0, 0.3
    num, den = MASTER.tf()
    rig = Rig(plant=MASTER, drive_pole_hz=400.0, drive_gain=1.5, drive_rolloff_hz=600.0, drive_rolloff_damping=z)
    f = np.geomspace(0.5, 2400.0, 300)
    expected = tf_zoh_response(1.5 * p * w * w * num, np.polymul(np.polymul(den, [1.0, p]), [1.0, 2 * z * w, w * w]),
                               f, fs)
    np.testing.assert_allclose(rig_response(rig, f, fs), expected, rtol=1e-8, atol=1e-14 * np.max(np.abs(expected)))


def test_the_unmodelled_dynamics_are_as_stated():
    """with_unmodelled_dynamics: the second mode at 3 times the band's top, -30 dB there (the
    continuous responses), the cubic force 1 % of the linear one at the largest stretch, the noise
    the same fraction of the new output."""
    for case in (random_rig(0), random_rig(1, plant="two-mass")):
        new = with_unmodelled_dynamics(case)
        (extra,) = new.rig.parallel_modes
        single = isinstance(case.rig.plant, ReducedModel)
        top = min((4.0 if single else 3.0) * case.truth.resonance_hz, case.f_hi_hz)
        assert extra.resonance_hz == pytest.approx(3 * top, rel=1e-12) and 0.01 <= extra.damping_ratio <= 0.05
        ratio = abs(extra.response(top)) / abs(case.rig.plant.response(top))
        assert 20 * np.log10(ratio) == pytest.approx(-30.0, abs=1e-9)
        stretch = spring_stretch(replace(new.rig, cubic_stiffness_n_per_m3=0.0), case.command_n, case.fs_hz)
        k = case.rig.plant.stiffness if single else case.rig.plant.transmission_stiffness
        assert new.rig.cubic_stiffness_n_per_m3 * np.max(np.abs(stretch)) ** 2 == pytest.approx(0.01 * k, rel=1e-9)
        assert new.truth.resonance_hz == case.truth.resonance_hz  # the truth is the device's own mode
        if single:  # (simulating a two-mass case's hardening spring again takes 3 s)
            clean = simulate_rig(replace(new.rig, noise_rms=0.0), case.command_n, case.fs_hz)
            assert new.rig.noise_rms == pytest.approx(case.noise_rel * np.std(clean), rel=1e-9)


def test_a_random_actuator_rig_keeps_its_stated_ranges():
    for seed in range(4):
        case = random_actuator_rig(seed)
        rig, plant = case.rig, case.rig.plant
        assert case.fs_hz == 40_000.0 and rig.output_kind == "velocity" and rig.latency_s == 1.2e-3
        assert isinstance(plant, FullModel) and 150.0 <= case.truth.resonance_hz <= 360.0
        antiresonance = np.sqrt((plant.transmission_stiffness + plant.user_stiffness) / plant.handle_mass) / (2 * np.pi)
        assert 0.35 <= antiresonance / case.truth.resonance_hz <= 0.85
        assert case.command_n.shape == (5, 80_000) and set(np.unique(case.command_n)) == {-1.0, 1.0}


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"parallel_modes": ("a mode",)}, "parallel_modes[0] = 'a mode' is not a ReducedModel"),
        ({"cubic_stiffness_n_per_m3": -1.0}, "cubic_stiffness_n_per_m3 = -1.0 must not be negative"),
        ({"cubic_stiffness_n_per_m3": 1e9, "backlash_m": 1e-5}, "backlash is simulated without a hardening spring"),
        ({"drive_rolloff_hz": 0.0}, "drive_rolloff_hz = 0.0 must be positive"),
    ],
)
def test_the_options_are_checked(kwargs, fragment):
    with pytest.raises(ParameterError) as info:
        Rig(**{"plant": MASTER, **kwargs})
    assert fragment in str(info.value)


def test_the_rk4_path_refuses_what_it_does_not_simulate():
    rig = Rig(plant=MASTER, coulomb_friction_n=0.05, parallel_modes=(ReducedModel(1.0, 1.0, 1e6),))
    with pytest.raises(ParameterError, match="this rig has parallel_modes"):
        simulate_rig(rig, np.ones(100), 5000.0)
