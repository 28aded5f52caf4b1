"""fit's held-out figure is the exported filter's, also where the filter is not the model the fit
compared with the log: a band-limited log (the force not held between samples), whose model the fit
compares as the continuous response and export writes as a Tustin filter.

At a low sample rate the unprewarped Tustin map moves a mode at f to (fs/pi) atan(pi f/fs): 72 Hz
at 610 Hz to 69.3 Hz, 1.5 half-power widths of a zeta 0.045 mode. Measured on the Silverbox (real
data, below) before this held: fit printed 4.01 (the continuous model's figure) while the exported
filter truly attenuated the held-out periods 1.72 (the independent check). Now export prewarps at
the resonance by default for such a model, and fit scores the filter export writes.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from sysid.io.logs import write_log
from sysid.models import ReducedModel
from tests.cancellation.test_verify_estimator import filter_check, run
from tests.conftest import REALDATA

FS = 610.35
PERIOD = 1024
DEVICE = ReducedModel.from_resonance(0.05, 72.0, 0.045)


def _multisine(periods: int, seed: int, noise_rel: float) -> tuple[np.ndarray, np.ndarray]:
    """A random-phase multisine on every odd line up to 240 Hz and the device's exact band-limited
    response to it (the continuous response at each line: no hold), with white output noise."""
    rng = np.random.default_rng(seed)
    k = np.arange(1, round(240.0 * PERIOD / FS), 2)
    phase = rng.uniform(0, 2 * np.pi, k.size)
    n = np.arange(periods * PERIOD)
    w = 2 * np.pi * k * FS / PERIOD
    num, den = DEVICE.tf()
    G = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    arg = 2 * np.pi * np.outer(n, k) / PERIOD + phase
    u = np.cos(arg).sum(axis=1)
    x = (np.abs(G) * np.cos(arg + np.angle(G))).sum(axis=1)
    return u, x + noise_rel * np.std(x) * rng.standard_normal(x.size)


def _log(path: Path, periods: int, seed: int) -> Path:
    u, x = _multisine(periods, seed, 0.002)
    write_log(path, {"t0": (u, x)}, sample_rate_hz=FS)
    return path


def _fitted(tmp_path: Path, fit_log: Path) -> tuple[dict, Path]:
    model = tmp_path / "model.json"
    res = run("fit", fit_log, "-o", model, "--force")
    assert res.exit_code == 0, res.output
    return json.loads(model.read_text()), model


def _exported(model: Path, path: Path, *options) -> Path:
    res = run("export", model, "-o", path, "--force", *options)
    assert res.exit_code == 0, res.output
    return path


def test_a_band_limited_log_is_scored_as_the_prewarped_filter_export_writes(tmp_path):
    fit_log, held = _log(tmp_path / "fit.h5", 6, 1), _log(tmp_path / "held.h5", 6, 2)
    doc, model = _fitted(tmp_path, fit_log)
    red = doc["reduced"]
    assert doc["etfe"]["intersample"] == "bl"
    assert red["resonance_hz"] == pytest.approx(72.0, rel=0.01)
    band = red["heldout"]["band_hz"]
    filt = _exported(model, tmp_path / "filter.json")
    assert json.loads(filt.read_text())["prewarp_hz"] == pytest.approx(red["resonance_hz"], rel=1e-9)
    independent = min(filter_check(filt, band, [held], period=PERIOD))
    unwarped = min(filter_check(_exported(model, tmp_path / "plain.json", "--prewarp-hz", "0"), band, [held],
                                period=PERIOD))
    printed = red["heldout"]["attenuation_median"]
    print(f"fit {printed:.4g}, the exported filter on new periods {independent:.4g}, unprewarped {unwarped:.4g}")
    # Measured: fit 14.8, the filter on new periods 14.77, unprewarped 2.66
    assert printed == pytest.approx(independent, rel=0.10)
    assert unwarped < 0.2 * independent  # the warp alone: what the default prewarp keeps
    assert red["quality"]["verdict"] == "good"


def test_silverbox_fit_figure_is_what_the_exported_filter_does_on_other_periods(tmp_path):
    path = REALDATA / "silverbox" / "Schroeder80mV.mat"
    if not path.is_file():
        pytest.skip(f"real data file {path} is absent (the real data folder is not part of the repository)")
    from scipy.io import loadmat

    d = loadmat(path)
    u, y = (np.asarray(d[k], float).ravel() for k in ("V1", "V2"))
    u, y = u - u.mean(), y - y.mean()
    start = 10584 + PERIOD  # README: the period repeats 11 times from 10584; the first is the transient
    parts = {}
    for name, first in (("fit", start), ("held", start + 5 * PERIOD)):
        sl = slice(first, first + 5 * PERIOD)
        parts[name] = tmp_path / f"{name}.h5"
        write_log(parts[name], {"t0": (u[sl], y[sl])}, sample_rate_hz=FS)
    doc, model = _fitted(tmp_path, parts["fit"])
    band = doc["reduced"]["heldout"]["band_hz"]
    independent = min(filter_check(_exported(model, tmp_path / "filter.json"), band, [parts["held"]]))
    printed = doc["reduced"]["heldout"]["attenuation_median"]
    print(f"fit {printed:.4g} over {band[0]:.4g}-{band[1]:.4g} Hz, the exported filter on periods 6-10 "
          f"{independent:.4g}")
    # Measured: fit 4.11, the exported filter on periods 6-10 4.38 (before: 4.01 against 1.72)
    assert printed == pytest.approx(independent, rel=0.15)
