"""The reduced (cancellation) model's fit (sysid.identification.reduced_fit): the default band, Eq. 6's sign rule
against the full model and against the true master, the fit without a full model, bad bands."""

import numpy as np
import pytest

from sysid.errors import FitError, ParameterError
from sysid.identification.etfe import etfe, etfe_from_recording
from sysid.identification.full_fit import fit_full
from sysid.identification.reduced_fit import fit_reduced
from sysid.io.logs import read_log
from sysid.sampled import tustin_response
from sysid.simulated_rig import simulate_master
from sysid.teleoperation.internal_loop import master_zoh_response
from sysid.testbed import DEFAULT_TESTBED
from tests.conftest import DATA, FS, rigid_axis_etfe, sweep


def test_reduced_model_cancels_without_reversing_the_loop(paper_fit):
    truth, fr, full, red = paper_fit
    lo, hi = red.band_hz
    # Default band: 0.8 to 3 times the fitted structural resonance, clipped to the data (207 Hz).
    f_res = full.resonances_hz[-1]
    np.testing.assert_allclose(red.band_hz, (0.8 * f_res, min(3 * f_res, fr.f_hz[-1])), rtol=0.01)
    f = np.geomspace(lo, hi, 2000)
    Gf = master_zoh_response(truth, f, FS)
    Gh = tustin_response(*red.model.tf(), f, FS)  # the Tustin filter export writes
    # Eq. 6 by its consequence against the TRUE response: where the cancelled loop gain changes sign
    # (Re(Ghat/Gf) > 1), the residual |1 - Ghat/Gf| stays below 1/2, the verdict's threshold; the fit
    # keeps Re <= 0.9 or |1 - r| <= 0.4 against its full model.
    r = Gh / Gf
    reversed_ = np.real(r) > 1.0
    assert reversed_.any() and np.max(np.abs(1 - r[reversed_])) < 0.5
    # ... and attenuates at the structural mode by more than the paper's 3 (measured 12.6).
    at = np.abs(Gf) / np.abs(Gf - Gh)
    assert np.median(at[np.abs(f - f_res) <= 0.05 * f_res]) > 3.0
    # Deliberately small below 10 Hz (measured <= 0.04 of |Gf| at 1-10 Hz).
    fl = np.geomspace(1, 10, 50)
    assert np.all(np.abs(tustin_response(*red.model.tf(), fl, FS)) < 0.2 * np.abs(master_zoh_response(truth, fl, FS)))


def test_reduced_model_against_the_true_master_is_sign_safe_and_stabilising():
    # Noise-free logs of the ideal default testbed, and the exact master as the full model: the
    # reduced fit, judged on the true Gf and the true contact loop (data/testbed.json).
    from sysid.identification.full_fit import FullFit
    from sysid.io.testbed_file import load_testbed
    from sysid.sampled import tustin
    from sysid.teleoperation.internal_loop import Compensation, lambda_max

    truth = DEFAULT_TESTBED.master_model()
    F = np.tile(sweep(), (2, 1))
    fr = etfe(F, simulate_master(DEFAULT_TESTBED.ideal(), F, FS), FS)
    modes = truth.modes()
    exact = FullFit(model=truth, uncertainties={}, band_hz=(1.0, 207.0), nrmse=0.0, supported=True,
                    message="the truth", resonances_hz=tuple(m.frequency_hz for m in modes),
                    damping_ratios=tuple(m.damping_ratio for m in modes))
    red = fit_reduced(fr, full=exact)
    f = np.geomspace(*red.band_hz, 2000)
    Gf = master_zoh_response(truth, f, FS)
    Gh = tustin_response(*red.model.tf(), f, FS)
    # The constraint holds with its margins against the reference it was given (the constraint is
    # enforced on the fit's bins and a 200-point grid, this grid is finer): Re(r) <= 0.9 or
    # |1 - r| <= 0.4 at every frequency.
    r = Gh / Gf
    assert np.all((np.real(r) < 0.905) | (np.abs(1 - r) < 0.405))
    f_res = modes[-1].frequency_hz
    at = np.abs(Gf) / np.abs(Gf - Gh)
    # Measured 11.3 at the mode, median 5.9 (with Re(r) <= 0.9 everywhere: 4.4 and 2.5).
    assert np.median(at[np.abs(f - f_res) <= 0.05 * f_res]) > 3.5
    tb = load_testbed(DATA / "testbed.json")
    std = lambda_max(truth, tb).lambda_max
    can = lambda_max(truth, tb, compensation=Compensation(cancel_ba=tustin(*red.model.tf(), FS))).lambda_max
    # The stability target (cancellation at least triples lambda_max) on the true loop: measured
    # 146 / 5.56 = 26 (25.2 with Re(r) <= 0.9 everywhere).
    assert can > 3 * std


def test_reduced_fit_without_a_full_model_on_a_pure_mass_damper():
    # An EMPS-like rigid axis, 1/(M s^2 + B s): no supported full model (test_fit.py checks the
    # verdict), so the fit without one (no sign rule) over the top decade of the data.
    fr = rigid_axis_etfe()
    full = fit_full(fr)
    assert not full.supported and full.model is None
    red = fit_reduced(fr, full=full)
    # Top decade of the data: a mass of 2.5 kg (measured 0.1 % off).
    np.testing.assert_allclose(red.model.mass, 2.5, rtol=0.02)


def test_band_errors():
    fr = etfe_from_recording(read_log(DATA / "paper-testbed.h5"))
    with pytest.raises(ParameterError, match="empty"):
        fit_reduced(fr, band=(100.0, 50.0))
    with pytest.raises(ParameterError, match="Nyquist"):
        fit_reduced(fr, band=(100.0, 3000.0))
    with pytest.raises(FitError, match="no excitation"):
        fit_reduced(fr, band=(500.0, 1000.0))
