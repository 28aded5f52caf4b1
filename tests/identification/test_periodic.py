"""Period detection (sysid.identification.periodic): multisines with a lead-in are found, sweeps are not periodic."""

import numpy as np

from sysid.identification.etfe import etfe
from sysid.identification.periodic import detect_period
from sysid.models import FullModel
from sysid.simulated_rig import simulate_master
from sysid.teleoperation.internal_loop import master_zoh_response
from sysid.testbed import DEFAULT_TESTBED
from tests.identification.test_etfe import paper_sweep


def _multisine(period, n_periods, fs, rng, lead=0):
    k = np.arange(1, period // 4, 2)  # odd bins, up to fs/4
    phases = -np.pi * k * (k - 1) / k.size  # Schroeder phases
    t = np.arange(period)
    one = np.sum(np.cos(2 * np.pi * np.outer(k, t) / period + phases[:, None]), axis=0)
    one /= np.abs(one).max()
    return np.concatenate([0.3 * rng.standard_normal(lead), np.tile(one, n_periods)]), k


def test_periodic_multisine_is_detected_and_averaged_per_period(rng):
    model = FullModel(0.2, 0.3, 4000.0, 3.0, 300.0, 15.0)  # modes ~4.6 and ~30 Hz, fast decay
    fs, period = 1000.0, 2000
    force, k = _multisine(period, 6, fs, rng, lead=1500)
    P, start, n = detect_period(force)
    assert (P, n) == (period, 6) and abs(start - 1500) <= 2
    x = _simulate(model, force, fs)
    fr = etfe(force, x, fs, smooth=1)
    assert fr.leakage == "periodic" and fr.n_trials == 5 and fr.period_samples == period
    np.testing.assert_allclose(fr.f_hz, k * fs / period)  # only the excited bins are kept
    G = master_zoh_response(model, fr.f_hz, fs)
    # Steady state after the first period (slowest mode decays by e^-13 per period): exact up to
    # the leftover transient, measured 2e-6.
    np.testing.assert_allclose(fr.raw_response, G, rtol=1e-4)


def _simulate(model, force, fs):
    from dataclasses import replace

    tb = DEFAULT_TESTBED.ideal()
    master = replace(tb.master, motor_mass=model.motor_mass, handle_mass=model.handle_mass,
                     transmission_stiffness=model.transmission_stiffness,
                     transmission_damping=model.transmission_damping)
    user = replace(tb.user, stiffness=model.user_stiffness, damping=model.user_damping, mass=0.0)
    return simulate_master(replace(tb, master=master, user=user), force, fs)


def test_sweep_is_not_mistaken_for_a_periodic_signal():
    assert detect_period(paper_sweep()) == (0, 0, 0)
