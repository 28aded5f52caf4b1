"""`teleid fit` on real measurements of other people's systems (../shared/realdata, see its README).

The tests skip where that folder is absent (a user's clone); the data are never copied here. The
files are read like anyone's: their variables are named with the generic options and the rate is
given where the file has none; nothing is recognised by its names.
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
from tests.conftest import REALDATA

SILVERBOX_RATE_HZ = 1e7 / 2**14  # realdata README: the files carry no rate
SILVERBOX = {"input_name": "V1", "output_name": "V2", "rate_hz": SILVERBOX_RATE_HZ}
EMPS = {"input_name": "vir*gtau", "output_name": "qm"}  # force = gtau * vir [N]; time t gives the rate


def test_the_real_files_are_read_without_a_warning(realdata):
    rec = read_log(realdata / "silverbox" / "Schroeder80mV.mat", **SILVERBOX)
    assert rec.sample_rate_hz == SILVERBOX_RATE_HZ and rec.warnings == ()
    assert "intersample" not in rec.attrs  # the reader says nothing about it: the fit decides
    rec = read_log(realdata / "emps" / "DATA_EMPS.mat", **EMPS)
    assert rec.sample_rate_hz == pytest.approx(1000.0, rel=1e-3) and rec.warnings == ()


def test_real_drive_signals_are_not_taken_as_saturated(realdata):
    # The flat-top detector's false-positive check on real drives (sysid.io.saturation.flat_top).
    from sysid.io.saturation import flat_top

    for name in ("Schroeder80mV.mat", "SNLS80mV.mat"):
        assert flat_top(read_log(realdata / "silverbox" / name, **SILVERBOX).trials[0].force) is None
    for name in ("DATA_EMPS.mat", "DATA_EMPS_PULSES.mat"):
        assert flat_top(read_log(realdata / "emps" / name, **EMPS).trials[0].force) is None


def _fit(tmp_path, path, *options):
    out = tmp_path / f"{path.stem}.json"
    res = CliRunner().invoke(cli, ["fit", str(path), "-o", str(out), "--force", *options])
    return res, (json.loads(out.read_text()) if res.exit_code == 0 else None)


SILVERBOX_FLAGS = ["--input-column", "V1", "--output-column", "V2", "--rate", "610.35"]


@pytest.fixture(scope="module")
def silverbox_bl(tmp_path_factory):
    """``teleid fit`` of Schroeder80mV.mat through the generic flags, both voltages sampled by one ADC
    from band-limited signals (realdata README): ``--intersample bl``."""
    if not REALDATA.is_dir():
        pytest.skip(f"real data folder {REALDATA} is absent (it is not part of the repository)")
    res, d = _fit(tmp_path_factory.mktemp("silverbox"), REALDATA / "silverbox" / "Schroeder80mV.mat",
                  *SILVERBOX_FLAGS, "--intersample", "bl")
    assert res.exit_code == 0, res.output
    return d


def test_cli_silverbox_is_one_mode_at_72_hz(silverbox_bl):
    d = silverbox_bl
    # README: a 1024-sample Schroeder period repeated 11 times from sample 10584; the first is
    # dropped as the transient, so 10 periods should be averaged (we find whole periods that agree to
    # 2 % of the peak and average at least 8 of them).
    assert d["etfe"]["leakage"] == "periodic" and d["etfe"]["period_samples"] == 1024 and d["etfe"]["n_records"] >= 8
    # A single mass-spring-damper: the two-mass model is not supported, and says so.
    assert d["full"] is None and d["full_verdict"]["supported"] is False
    # 72 +- 2 Hz (README: an independent second-order fit found 72.5 Hz, zeta 0.05; measured 72.74 Hz,
    # zeta 0.048).
    assert abs(d["reduced"]["resonance_hz"] - 72.0) <= 2.0
    assert 0.03 < d["reduced"]["damping_ratio"] < 0.07


def test_cli_silverbox_through_the_generic_flags_chooses_the_intersample_from_data(realdata, tmp_path, silverbox_bl):
    # A held force would give 76.7 Hz (measured with --intersample zoh and no delay); the data lead
    # what a hold gives, so the band-limited assumption is chosen, and the result is the one with
    # --intersample bl (measured 72.49 Hz both ways).
    res, d = _fit(tmp_path, realdata / "silverbox" / "Schroeder80mV.mat", *SILVERBOX_FLAGS)
    assert res.exit_code == 0, res.output
    assert d["etfe"]["intersample"] == "bl" and "intersample: bl (the response leads" in res.stdout
    assert abs(d["reduced"]["resonance_hz"] - 72.0) <= 2.0
    assert d["reduced"]["resonance_hz"] == silverbox_bl["reduced"]["resonance_hz"]
    # A nonlinear (Duffing) device averaged over 9 periods: one linear mode misses it by far more
    # than the noise (measured held-out chi2 ~5900 per bin), yet as a filter it attenuates every
    # held-out period around the mode alike (measured 4.6-4.8): the verdict judges the filter by
    # that consequence, and the misfit widens the stated uncertainties instead.
    held = d["reduced"]["heldout"]
    assert held["chi2"] > 100 and d["reduced"]["quality"]["verdict"] == "good"
    assert min(held["attenuation"]) >= 2.0 and held["attenuation_median"] >= 2.0


def test_cli_silverbox_without_flags_is_refused_for_want_of_a_rate(realdata, tmp_path):
    path = realdata / "silverbox" / "Schroeder80mV.mat"
    res, _ = _fit(tmp_path, path)
    assert res.exit_code == 1
    assert res.stderr == (f"Error: {path}: no time variable ('t' or 'time') and no --rate: give the sample rate "
                          "with --rate\n")


def test_cli_emps_is_a_95_kg_mass_without_structural_resonance(realdata, tmp_path):
    # Mass within 15 % of the published 95.11 kg and no structural resonance (measured 97.1 kg from
    # the top decade; the closed-loop controller biases the estimate below ~2 Hz).
    res, d = _fit(tmp_path, realdata / "emps" / "DATA_EMPS.mat", "--input-column", "vir*gtau", "--output-column", "qm")
    assert res.exit_code == 0, res.output
    # "Stiffness near 0": the spring is negligible against the mass in the band (measured
    # k / (m w^2) = 5 % at the band's lower edge).
    p = d["reduced"]["parameters"]
    assert p["stiffness"] < 0.1 * p["mass"] * (2 * np.pi * d["reduced"]["band_hz"][0]) ** 2
    # No structural resonance: the full model is refused. (The closed loop's force differs from
    # period to period, so H1 is used; its smoothed curve shows a bump at 10 Hz that a two-mass fit
    # then tries and the verdict rejects: one mode, undetermined parameters, no gain over one mass.)
    assert d["full"] is None and d["full_verdict"]["verdict"] == "unsupported"
    assert d["etfe"]["estimator"] == "h1"
    assert abs(d["reduced"]["parameters"]["mass"] / 95.11 - 1) < 0.15
    # The reader takes the named columns without a warning; the only warnings are the verdict's: a
    # mass-damper misses a closed-loop axis by more than the noise (measured chi_rms 21, "poor").
    warned = [line for line in res.stderr.splitlines() if line.startswith("warning:")]
    assert all(w.startswith(("warning: the reduced model is poor", "warning: Eq. 6's sign rule")) for w in warned)
    assert d["reduced"]["quality"]["verdict"] == "poor"


@pytest.mark.slow
def test_silverbox_snls_is_one_mode_and_its_resonance_moves_down(realdata):
    # README: noise of rising amplitude, then multisines; the resonance moves with amplitude
    # (about 68-70 Hz). The two-mass model must be rejected (it only absorbs low-frequency noise
    # with an invented 0.8 Hz mode: measured no gain over one mode, 1.00x), and the one-mode
    # resonance must sit below the small-signal Schroeder value (measured 69.8 Hz vs 72.7 Hz).
    rec = read_log(realdata / "silverbox" / "SNLS80mV.mat", **SILVERBOX)
    fr = etfe_from_recording(rec, detrend=True, intersample="bl")
    full = fit_full(fr)
    # rejected either way: no gain over one mode, or the second mode's masses undetermined
    assert not full.supported and ("single mass-spring-damper" in full.message or "undetermined" in full.message)
    red = fit_reduced(fr, full=full)
    assert 67.0 <= red.model.resonance_hz <= 71.0
