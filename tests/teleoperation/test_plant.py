"""The master's drive chain between ticks against the sampled chain the cancellation filter is made from."""

import numpy as np
import pytest

from sysid.sampled import z_at, zoh_response
from sysid.teleoperation.plant import drive_chain
from sysid.testbed import DEFAULT_TESTBED
from tests.conftest import chain_of

FS = 5000.0
F = np.geomspace(0.5, FS / 2 * 0.999, 300)


def chain_response(chain, f_hz, fs_hz):
    """xm / F of x[k+1] = Ad x[k] + b_early F[k-d-1] + b_late F[k-d], solved at each z (no eigen-decomposition)."""
    out = []
    for z in z_at(f_hz, fs_hz):
        x = np.linalg.solve(z * np.eye(5) - chain.Ad, chain.b_early / z + chain.b_late)
        out.append(x[0] * z ** -chain.delay_ticks)
    return np.array(out)


@pytest.mark.parametrize("delay_s, pole_hz", [
    (0.0012, 400.0),  # data/testbed-realistic.json's chain: 6 whole ticks
    (0.00123, 400.0),  # a fraction of a tick (phi = 0.15)
    (0.00123, None),  # latency only
    (0.0, 300.0),  # pole only
    (0.3e-4, 250.0),  # less than a tick
])
def test_the_drive_chain_is_the_zoh_response_of_the_delayed_master_through_the_pole(delay_s, pole_hz):
    master = DEFAULT_TESTBED.master_model()
    A, B, _, _ = master.state_space()
    chain = drive_chain(A, B, 1 / FS, delay_s=delay_s, pole_hz=pole_hz)
    mc = chain_of(delay_s=delay_s, drive_pole_hz=pole_hz)
    expected = zoh_response(*mc.tf(master, sensor=False), F, FS, delay_s=delay_s)
    # Two routes to the exact sampled e^{-s tau} Gf(s) D(s): sub-stepped ZOH matrices solved at each z,
    # and the modified z-transform's residues; 1e-8 covers the residue form's rounding near the 3 Hz
    # hand mode (poles within 4e-3 of z = 1; the match is 1e-9 in practice).
    np.testing.assert_allclose(chain_response(chain, F, FS), expected, rtol=1e-8)
    assert chain.delay_ticks == int(np.floor(delay_s * FS + 1e-9))


def test_without_a_pole_the_drives_state_stays_zero_and_noise_acts_as_the_command():
    A, B, _, _ = DEFAULT_TESTBED.master_model().state_space()
    chain = drive_chain(A, B, 1 / FS, delay_s=2 / FS, pole_hz=None)
    assert np.all(chain.Ad[4, :4] == 0) and np.all(chain.Ad[:4, 4] == 0)
    assert chain.b_early[4] == chain.b_late[4] == chain.b_noise[4] == 0
    np.testing.assert_array_equal(chain.b_early, 0.0)  # whole ticks: the command is held over the period
    np.testing.assert_allclose(chain.b_late, chain.b_noise, rtol=1e-15)


def test_with_a_pole_the_actuator_noise_bypasses_it():
    # The noise acts at the motor, after the drive: as the master's own input over T, the drive's state untouched.
    from sysid.sampled import zoh_matrices

    A, B, _, _ = DEFAULT_TESTBED.master_model().state_space()
    chain = drive_chain(A, B, 1 / FS, delay_s=0.0, pole_hz=400.0)
    _, Bd = zoh_matrices(A, B, 1 / FS)
    # expm of the augmented system rounds otherwise than of the master alone: 1e-10 relative on the
    # smallest element (xh, 1e-10 m).
    np.testing.assert_allclose(chain.b_noise[:4], Bd[:, 0], rtol=1e-9)
    assert chain.b_noise[4] == 0.0
