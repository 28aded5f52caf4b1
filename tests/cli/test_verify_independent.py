"""``teleid verify``'s data-based attenuation against an independent computation of the same figure.

The exported filter (``b``, ``a`` from FILTER.json) predicts the motion the force induces; its
attenuation of held-out trials, |X| / |X - X_hat| over a band, is computed here from nothing but the
log's samples, scipy's cross- and auto-spectra (H1) and scipy's ``freqz`` of the filter: no teleid
code between the files and the number.
"""

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from scipy.signal import csd, freqz, welch

from cli.main import cli


def _run(*args):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def _h1_attenuation(log, filter_file, band_hz, period: int) -> float:
    """Median over the band's excited lines of |H1| / |H1 - H_filter|, H1 from whole periods after
    the first (steady state: a periodic input needs no window)."""
    filt = json.loads(filter_file.read_text())
    fs = filt["sample_rate_hz"]
    with h5py.File(log) as h5:
        trials = [(h5[f"trials/{k}/force"][()], h5[f"trials/{k}/position"][()]) for k in sorted(h5["trials"])]
    pfy = pff = 0.0
    for force, position in trials:
        options = {"fs": fs, "window": "boxcar", "nperseg": period, "noverlap": 0, "detrend": False}
        f, p_fy = csd(force[period:], position[period:], **options)
        _, p_ff = welch(force[period:], **options)
        pfy, pff = pfy + p_fy, pff + p_ff
    lines = (pff > 1e-6 * np.max(pff)) & (f >= band_hz[0]) & (f <= band_hz[1])
    h1 = pfy[lines] / pff[lines]
    _, predicted = freqz(filt["b"], filt["a"], worN=f[lines], fs=fs)
    return float(np.median(np.abs(h1) / np.abs(h1 - predicted)))


@pytest.mark.parametrize("smooth", [1, 3])
def test_verify_reports_the_exported_filters_attenuation_on_held_out_trials(paper_model, paper_filter, tmp_path,
                                                                            smooth):
    # Target: within 10 %. Measured with --smooth 1: 3.7394 against 3.7393 (the same bins, the same
    # ratio; verify's ETFE of a periodic log is the DFT ratio H1 forms). With smoothing the figures
    # part by what the boxcar changes.
    excitation, held, out = tmp_path / "exc.h5", tmp_path / "held.h5", tmp_path / "verify.json"
    _run("excite", "-o", excitation, "--shape", "multisine", "--f-start", 20, "--f-stop", 300, "--duration", 4,
         "--periods", 4)
    _run("record", "-e", excitation, "-o", held, "--trials", 3, "--seed", 7)  # trials the fit never saw
    f_r = json.loads(paper_model.read_text())["reduced"]["resonance_hz"]
    band = (0.8 * f_r, 1.25 * f_r)
    _run("verify", paper_model, held, "--filter", paper_filter, "--band", *band, "--smooth", smooth, "-o", out)
    ours = json.loads(out.read_text())["attenuation"]["data_median"]
    independent = _h1_attenuation(held, paper_filter, band, period=4 * 5000 // 4)
    assert ours == pytest.approx(independent, rel=0.10)
    assert ours > 2.0  # and the filter does attenuate: the comparison is not of two failures
