"""`teleid fit` on real measurements of other people's systems (../shared/realdata, see its README).

The tests skip where that folder is absent (a user's clone); the data are never copied here.
"""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.identification.etfe import etfe_from_recording
from sysid.identification.full_fit import fit_full
from sysid.identification.reduced_fit import fit_reduced
from sysid.io.logs import read_log


def test_silverbox_schroeder_reduced_resonance(realdata):
    rec = read_log(realdata / "silverbox" / "Schroeder80mV.mat")
    assert rec.sample_rate_hz == pytest.approx(1e7 / 2**14)
    assert rec.attrs["intersample"] == "bl"  # both voltages sampled by one ADC
    fr = etfe_from_recording(rec, detrend=True)
    # README: a 1024-sample Schroeder period repeated 11 times from sample 10584; the first is
    # dropped as the transient, so 10 periods should be averaged (we find 10 whole periods that
    # agree to 2 % of the peak and average 9 of them).
    assert fr.leakage == "periodic" and fr.period_samples == 1024 and fr.n_trials >= 8
    full = fit_full(fr)
    # A single mass-spring-damper: the two-mass model is not supported, and says so.
    assert not full.supported
    red = fit_reduced(fr, full=full)
    # Issue 3: 72 +- 2 Hz (README: an independent second-order fit found 72.5 Hz, zeta 0.05;
    # measured 72.74 Hz, zeta 0.048).
    assert abs(red.model.resonance_hz - 72.0) <= 2.0
    assert 0.03 < red.model.damping_ratio < 0.07


def test_emps_mass_and_no_structural_resonance(realdata):
    rec = read_log(realdata / "emps" / "DATA_EMPS.mat")  # force vir*gtau, position qm, time t
    assert rec.sample_rate_hz == pytest.approx(1000.0, rel=1e-3)
    fr = etfe_from_recording(rec)
    full = fit_full(fr)
    # Issue 3: no structural resonance in the data, and the fit must not invent one.
    assert not full.supported and full.model is None
    assert "no structural resonance" in full.message
    red = fit_reduced(fr, full=full)
    # Issue 3: mass within 15 % of the published 95.11 kg (measured 99.3 kg, +4 %, from the top
    # decade 3.6-36 Hz; the closed-loop controller biases the estimate below ~2 Hz).
    np.testing.assert_allclose(red.model.mass, 95.11, rtol=0.15)
    # "Stiffness near 0": the spring is negligible against the mass in the band (measured
    # k / (m w^2) = 5 % at the band's lower edge).
    w_lo = 2 * np.pi * red.band_hz[0]
    assert red.model.stiffness < 0.1 * red.model.mass * w_lo**2


def test_cli_on_matlab_files(realdata, tmp_path):
    runner = CliRunner()
    out = tmp_path / "sb.json"
    res = runner.invoke(cli, ["fit", str(realdata / "silverbox" / "Schroeder80mV.mat"), "-o", str(out),
                              "--detrend"])
    assert res.exit_code == 0, res.output
    d = json.loads(out.read_text())
    assert d["full"] is None and d["full_verdict"]["supported"] is False
    assert abs(d["reduced"]["resonance_hz"] - 72.0) <= 2.0
    out = tmp_path / "emps.json"
    res = runner.invoke(cli, ["fit", str(realdata / "emps" / "DATA_EMPS.mat"), "-o", str(out),
                              "--input", "vir*gtau", "--output", "qm"])
    assert res.exit_code == 0, res.output
    d = json.loads(out.read_text())
    assert d["full"] is None and "no structural resonance" in d["full_verdict"]["message"]
    assert abs(d["reduced"]["parameters"]["mass"] / 95.11 - 1) < 0.15


def test_silverbox_snls_is_one_mode_and_its_resonance_moves_down(realdata):
    # README: noise of rising amplitude, then multisines; the resonance moves with amplitude
    # (about 68-70 Hz). The two-mass model must be rejected (it only absorbs low-frequency noise
    # with an invented 0.8 Hz mode: measured no gain over one mode, 1.00x), and the one-mode
    # resonance must sit below the small-signal Schroeder value (measured 69.8 Hz vs 72.7 Hz).
    fr = etfe_from_recording(read_log(realdata / "silverbox" / "SNLS80mV.mat"), detrend=True)
    full = fit_full(fr)
    assert not full.supported and "single mass-spring-damper" in full.message
    red = fit_reduced(fr, full=full)
    assert 67.0 <= red.model.resonance_hz <= 71.0
