"""The coupled cancellation filter: the exact sampled (M s^2 + B s + K)^-1 with each axis's chain, its
one-axis case, its diagonal, and the structural model a perfect identification gives."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.signal import ss2tf

from sysid.cancellation.coupled_filter import (
    coupled_filter,
    default_coupled_filter,
    per_axis_filter,
    structural_model,
)
from sysid.cancellation.filter_design import reduced_from_truth
from sysid.chain import DrivePole
from sysid.coupled import CoupledModel
from sysid.coupled_testbed import (
    BUNDLED_COUPLED_TESTBEDS,
    CoupledEnvironment,
    CoupledMaster,
    CoupledSlave,
    CoupledTestbed,
    CoupledUser,
)
from sysid.errors import ParameterError
from sysid.models import ReducedModel
from sysid.sampled import zoh_response
from sysid.testbed import DEFAULT_TESTBED
from tests.conftest import chain_of

FS = 5000.0
F = np.array([0.0, 1.0, 20.0, 60.0, 71.0, 75.0, 300.0, 2499.0])
CHAINS = (chain_of(delay_s=0.00123, drive_pole_hz=400.0), chain_of(),
          chain_of(delay_s=0.0004))


def coupled_model() -> CoupledModel:
    return CoupledModel(np.diag([0.12, 0.10, 0.14]), [[2.0, -0.3, 0.0], [-0.3, 2.0, -0.3], [0.0, -0.3, 2.0]],
                        [[18000.0, -3000.0, -1500.0], [-3000.0, 15000.0, -3000.0], [-1500.0, -3000.0, 21000.0]])


def one_axis_testbed() -> CoupledTestbed:
    """The bundled one-axis testbed written as an N-axis testbed of one axis."""
    m, u, s, e = DEFAULT_TESTBED.master, DEFAULT_TESTBED.user, DEFAULT_TESTBED.slave, DEFAULT_TESTBED.environment
    master = CoupledMaster(((m.motor_mass,),), ((m.handle_mass,),), ((m.transmission_stiffness,),),
                           ((m.transmission_damping,),), m.encoder_resolution, m.actuator_noise, m.force_resolution,
                           m.force_limit)
    return CoupledTestbed(master, CoupledUser((u.stiffness,), (u.damping,), (u.mass,), u.drift),
                          CoupledSlave((s.mass,), s.kp, s.kd, s.force_sensor_noise, s.encoder_resolution),
                          CoupledEnvironment(e.stiffness, e.damping, e.position, (1.0,)), DEFAULT_TESTBED.loop,
                          name="one")


def test_each_entry_is_the_modified_z_transform_of_its_chain():
    """Entry (i, j): e^{-s tau_j} D_j(s) G_ij(s), its input held, sampled before the tick's force acts
    (sysid.sampled.zoh_response, the one-axis filter's discretisation), entry by entry."""
    model = coupled_model()
    H = coupled_filter(model, FS, chains=CHAINS).response(F)
    A, B, C, D = model.state_space()
    for j, chain in enumerate(CHAINS):
        num, den = ss2tf(A, B, C, D, input=j)
        for i in range(3):
            n_ij, d_ij = chain.apply(np.trim_zeros(num[i], "f"), den, sensor=False)
            ref = zoh_response(n_ij, d_ij, F, FS, delay_s=chain.delay_s)
            np.testing.assert_allclose(H[:, i, j], ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())


@pytest.mark.parametrize("chain", [chain_of(), chain_of(delay_s=0.00123, drive_pole_hz=400.0)])
def test_one_axis_it_is_the_one_axis_zoh_filter(chain):
    red = ReducedModel(0.12, 5.4, 24_500.0)
    one = chain.filter(red, FS, method="zoh")
    filt = coupled_filter(CoupledModel([[red.mass]], [[red.damping]], [[red.stiffness]]), FS, chains=[chain])
    np.testing.assert_allclose(filt.response(F)[:, 0, 0], one.response(F), rtol=1e-9)


def test_without_delay_the_filter_carries_none():
    filt = coupled_filter(coupled_model(), FS, chains=CHAINS, include_delay=False)
    assert [c.delay_s for c in filt.chains] == [0.0, 0.0, 0.0]
    assert filt.chains[0].get(DrivePole).hz == 400.0
    with pytest.raises(ParameterError, match="2 chains for a 3-axis model"):
        coupled_filter(coupled_model(), FS, chains=CHAINS[:2])


def test_per_axis_is_the_diagonal():
    filt = coupled_filter(coupled_model(), FS, chains=CHAINS)
    H, P = filt.response(F), per_axis_filter(filt).response(F)
    idx = np.arange(3)
    # the same entries through a three times larger linear solve: equal to its rounding
    np.testing.assert_allclose(P[:, idx, idx], H[:, idx, idx], rtol=1e-12, atol=1e-12 * np.abs(H).max())
    off = ~np.eye(3, dtype=bool)
    coupled = (F > 0) & (F < 1000)  # at Nyquist the off-diagonal entries (s^-4 and faster) have vanished
    assert np.all(P[:, off] == 0) and np.all(np.abs(H[coupled][:, off]) > 1e-12)


def test_the_one_axis_structural_model_is_reduced_from_truth():
    """N = 1: the N-axis testbed's device is the one-axis FullModel, and its structural model the
    one-axis default cancellation model."""
    tb = one_axis_testbed()
    np.testing.assert_allclose(tb.motor_response(F[1:])[:, 0, 0], DEFAULT_TESTBED.master_model().response(F[1:]),
                               rtol=1e-12)
    got = structural_model(tb.master_model(), 1)
    ref = reduced_from_truth(DEFAULT_TESTBED.master_model())
    np.testing.assert_allclose([got.mass_matrix[0, 0], got.damping_matrix[0, 0], got.stiffness_matrix[0, 0]],
                               [ref.mass, ref.damping, ref.stiffness], rtol=1e-9)


@pytest.mark.parametrize("name", list(BUNDLED_COUPLED_TESTBEDS))
def test_the_structural_model_keeps_the_device_s_structural_modes(name):
    """The truncation keeps the N highest pole pairs exactly: det(M s^2 + B s + K) vanishes at them."""
    tb = BUNDLED_COUPLED_TESTBEDS[name]
    device = tb.master_model().modes()[-tb.n_axes:]
    model = structural_model(tb.master_model(), tb.n_axes).modes()
    np.testing.assert_allclose([m.frequency_hz for m in model], [m.frequency_hz for m in device], rtol=1e-9)
    np.testing.assert_allclose([m.damping_ratio for m in model], [m.damping_ratio for m in device], rtol=1e-7)


def _attenuation(G, Gh) -> np.ndarray:
    """The largest singular value of (G - G_hat) G^-1 at each frequency: the share of the worst direction's
    induced motion the filter leaves."""
    return np.array([np.linalg.svd((g - h) @ np.linalg.inv(g), compute_uv=False)[0] for g, h in zip(G, Gh)])


def test_the_default_filter_carries_the_testbed_s_chains_and_cancels_the_structural_band():
    from sysid.teleoperation.coupled_plant import master_system

    tb = replace(BUNDLED_COUPLED_TESTBEDS["3-axis-strong"], drive_pole_hz=(400.0, None, 250.0),
                 latency_s=(0.0012, 0.0, 0.0005))
    filt, how = default_coupled_filter(tb)
    assert [c.delay_s for c in filt.chains] == [0.0012, 0.0, 0.0005] and "coupled" in how
    modes = [m.frequency_hz for m in tb.master_model().modes()][-3:]
    f = np.linspace(0.8 * modes[0], 1.25 * modes[-1], 60)  # around the modes, as the one-axis verdict judges
    G = master_system(tb).response(f)
    coupled = _attenuation(G, filt.response(f))
    per_axis = _attenuation(G, per_axis_filter(filt).response(f))
    # The one-axis verdict's default --min-attenuation, 2, in the worst direction of every frequency; the
    # diagonal alone leaves the coupling's motion, which the strongly coupled device has in plenty.
    assert coupled.max() < 0.5, coupled.max()
    assert per_axis.max() > 1.0 > 0.5 > coupled.max(), per_axis.max()


def test_the_exported_filter_is_the_model_the_coupled_fit_compared_with_the_data():
    """The coupled fit judges its model by the sampled response a log of it shows
    (sysid.multiaxis.coupled_fit.sampled_response, its own residue form); the filter export
    writes must be that response, or the fit's verdict says nothing about the filter."""
    from sysid.multiaxis.coupled_fit import AxisChains, sampled_response

    model = coupled_model()
    delays = (0.00123, 0.0, 0.0004)
    chains = AxisChains(delays_s=delays, polarity=(1, 1, 1))
    ref = sampled_response(model, F[1:], FS, chains)
    got = coupled_filter(model, FS, chains=[chain_of(delay_s=t) for t in delays]).response(F[1:])
    np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
