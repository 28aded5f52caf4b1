"""The benchmark code imports, its baseline runs on a tiny input, and its harness measures what it says.

No timing is asserted: times belong to ``make bench`` on a known machine, not to a test.
"""

from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pytest

from benchmarks import baseline_fit, plain_rig_fit, run
from sysid.identification.excitation import SweepDesign, swept_sine
from sysid.io.logs import write_csv_trial
from sysid.simulated_rig import simulate_master
from sysid.testbed import DEFAULT_TESTBED


@pytest.fixture
def tiny_csvs(tmp_path):
    """Two noise-free trials: a 1 s log sweep 200 -> 1 Hz and a 1 s settling tail (10,000 samples).

    With the tail the record is (to 1e-9) a steady-state period, so even the plain DFT ratio of the
    baseline is free of leakage and must find the testbed's structural mode.
    """
    design = SweepDesign(f_start_hz=200.0, f_stop_hz=1.0, duration_s=1.0, tail_s=1.0)
    exc = swept_sine(design)
    tb = DEFAULT_TESTBED.ideal()
    position = simulate_master(tb, exc.force_n, exc.sample_rate_hz)
    paths = []
    for i in range(2):
        p = tmp_path / f"trial{i}.csv"
        write_csv_trial(p, exc.time_s, exc.force_n, position)
        paths.append(p)
    return paths


def test_baseline_runs_on_a_tiny_input_and_finds_the_structural_mode(tiny_csvs, tmp_path, capsys):
    out = tmp_path / "base.json"
    with np.errstate(all="ignore"):  # the plain script's random starts overflow on the way, as a user's would
        assert baseline_fit.main([*map(str, tiny_csvs), "-o", str(out), "--band", "2", "150"]) == 0
    result = json.loads(out.read_text())
    truth = DEFAULT_TESTBED.master_model().resonances_hz()
    # The structural mode is a sharp peak (damping ratio 0.03) sampled every 0.5 Hz with no leakage:
    # 2 % allows the ZOH's half-sample phase lag the hand-written continuous model does not have.
    np.testing.assert_allclose(result["full"]["resonances_hz"][-1], truth[-1], rtol=0.02)
    # The reduced model (Eq. 7) is a fit of one mode to a two-mode response over 0.5-2x the peak: its
    # resonance is near the structural one but not equal by construction, so only its band is checked.
    lo, hi = result["reduced"]["band_hz"]
    assert lo < truth[-1] < hi
    a = np.asarray(result["filter"]["a"])
    assert a[0] == 1.0 and np.all(np.abs(np.roots(a)) < 1), "bilinear of a positive m, b, k is stable"
    assert "full-model resonances" in capsys.readouterr().out


def test_the_plain_rig_fit_finds_one_mode_and_its_delay(tmp_path, rng):
    """Two trials of random binary force through a velocity sensor on one mode (80 Hz, damping ratio
    0.03) behind 1 ms: the plain script's one fit finds them. The reference the bench times teleid
    against must do its job."""
    from scipy.signal import cont2discrete, lfilter

    fs, m, f0, zeta, delay = 5000.0, 0.1, 80.0, 0.03, 5  # delay in samples: 1 ms
    w0 = 2 * np.pi * f0
    bz, az, _ = cont2discrete(([1.0, 0.0], [m, 2 * zeta * m * w0, m * w0**2]), 1 / fs, method="zoh")
    paths = []
    for i in range(2):
        force = np.where(rng.random(20000) < 0.5, -1.0, 1.0)
        velocity = np.concatenate([np.zeros(delay), lfilter(np.ravel(bz), az, force)[:-delay]])
        velocity += 1e-5 * rng.standard_normal(velocity.size)  # a sensor's noise
        paths.append(tmp_path / f"t{i}.csv")
        write_csv_trial(paths[-1], np.arange(force.size) / fs, force, velocity, output_kind="velocity")
    out = tmp_path / "plain.json"
    assert plain_rig_fit.main([*map(str, paths), "-o", str(out)]) == 0
    got = json.loads(out.read_text())
    # 0.5 %: a 2 Hz Welch resolution across a mode 5 Hz wide; the fit uses all its bins.
    np.testing.assert_allclose(got["resonance_hz"], f0, rtol=0.005)
    # The zero-order hold adds half a sample (0.1 ms) to the 1 ms, which a continuous model can only
    # see as delay; 0.05 ms (a quarter sample) for the noise and the window's bias over the band.
    np.testing.assert_allclose(got["delay_s"], 1e-3 + 0.5 / fs, atol=0.05e-3)
    assert got["output_kind"] == "velocity" and got["mass"] > 0


def test_run_timed_reports_the_childs_own_peak_memory_and_exit_status():
    big = run.run_timed([sys.executable, "-c", "import numpy as np; a = np.ones(40_000_000); print(a.sum())"])
    small = run.run_timed([sys.executable, "-c", "import sys; sys.exit(3)"])
    assert big.ok and big.stdout.strip() == "40000000.0"
    assert big.max_rss_b > 320e6, "40e6 float64 ones are 320 MB resident"
    assert small.returncode == 3 and small.max_rss_b < big.max_rss_b, "per-child, not the maximum over children"


def test_a_missing_command_is_reported_not_available():
    assert not run.command_available("no-such-command")
    assert run.command_available("excite")


def test_resonance_errors_and_table():
    text = run.resonance_errors([72.72, 2.97], [3.0, 72.0])
    assert text == "bio 2.97 Hz (-1.0 %), struct 72.72 Hz (+1.0 %)"
    assert "1 resonances" in run.resonance_errors([72.0], [3.0, 72.0])
    rows = [run.Figure("a", "1 s", "<= 2 s", True), run.Figure("bb", run.NA, "-", None, "why")]
    lines = run.table(rows).splitlines()
    assert lines[2].split(" | ")[3].strip() == "yes" and lines[3].split(" | ")[1].strip() == run.NA


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_c_filter_driver_compiles_and_times_an_exported_header(tmp_path):
    from sysid.cancellation.filter_design import discretize_reduced
    from sysid.io.c_header import c_header
    from sysid.models import ReducedModel

    header = tmp_path / "cancel.h"
    header.write_text(c_header(discretize_reduced(ReducedModel(0.12, 2.0, 18000.0), 5000.0)))
    (row,) = run.fig_c_filter(header, "")
    assert row.measured.endswith(" ns"), row
    assert float(row.measured.split()[0]) > 0


@pytest.mark.slow  # a teleid export process and a compile: seconds the fast tier need not spend twice
@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_coupled_c_filter_driver_compiles_and_times_an_exported_n_axis_header(tmp_path):
    (row,) = run.fig_coupled_c_filter(tmp_path, delays_s=(0.0012,))
    assert row.measured.endswith(" ns") and row.note.endswith("24 states"), row
    assert float(row.measured.split()[0]) > 0
