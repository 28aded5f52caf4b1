"""``teleid fit``'s summary agrees with itself and with ``verify``: an undetermined quantity is printed as
such, never as a number; an unsupported full model prints no parameters; the verdict says what it
judged, and where ``verify --loop`` would judge otherwise the fit says so with verify's own figure;
the held-out figures name their noise ceiling."""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from tests.conftest import DATA, FS, sweep


def _fit(*args):
    res = CliRunner().invoke(cli, ["fit", *map(str, args)])
    assert res.exit_code == 0, res.output
    return res


@pytest.fixture(scope="module")
def quick_start(tmp_path_factory):
    """The quick start's fit of the paper fixture (the README's pipeline), its summary and MODEL.json."""
    out = tmp_path_factory.mktemp("quick") / "model.json"
    res = _fit(DATA / "paper-testbed.h5", "-o", out)
    return res.stdout, json.loads(out.read_text()), out


def test_the_verdict_says_what_it_judged(quick_start):
    text, model, _ = quick_start
    lo, hi = model["reduced"]["heldout"]["band_hz"]
    assert f"judged: the exported filter on held-out records around the mode, {lo:.4g}-{hi:.4g} Hz, without a loop" \
        in text
    assert "noise ceiling" in text and "the other records' mean:" not in text


def test_what_verify_loop_warns_of_the_fit_says_with_the_same_figure(quick_start, tmp_path):
    """The fit is good around the mode, and the same filter amplifies the loop near the antiresonance
    (measured: 0.19 at 37 Hz): the fit names the amplification verify --loop then warns of, and verify
    says why both hold."""
    text, _, model = quick_start
    m = re.search(r"outside it the filter amplifies the fitted full model's motion at .* \(down to ([0-9.]+), a "
                  r"[0-9.]+-fold amplification, at ([0-9.]+) Hz\)", text)
    assert m is not None, text
    res = CliRunner().invoke(cli, ["verify", str(model), str(DATA / "paper-testbed.h5"), "--loop", "default"])
    assert res.exit_code == 0, res.output
    warned = [w for w in res.stderr.splitlines() if w.startswith("warning: model: the cancellation amplifies")]
    assert len(warned) == 1 and f"(down to {m.group(1)}, " in warned[0], (warned, m.groups())
    # the frequency to within a bin of verify's Welch grid (its model figures are on that grid, the
    # fit's on the ETFE's bins): measured 37 Hz in the fit, 37.33 Hz in verify
    at = re.search(r"amplification, at ([0-9.]+) Hz\)", warned[0])
    assert at is not None and abs(float(at.group(1)) - float(m.group(2))) <= 0.6, (warned, m.groups())
    assert "the fit judged the filter good around the mode only" in res.stdout


def test_an_undetermined_mode_and_an_unsupported_model_are_not_numbers(tmp_path):
    """A free mass (an EMPS-like rigid axis, 2.5 kg, no mode in any band): the stiffness, the mode and
    the full model's parameters are not printed as numbers; the mass is (within 2 %)."""
    from sysid.io.logs import write_log
    from sysid.simulated_rig import simulate_master
    from sysid.testbed import DEFAULT_TESTBED

    tb = DEFAULT_TESTBED
    master = replace(tb.master, motor_mass=2.0, handle_mass=0.5, transmission_stiffness=1e8,
                     transmission_damping=2 * np.sqrt(1e8 * 0.4))
    tb = replace(tb, master=master, user=replace(tb.user, stiffness=1e-3, damping=20.0, mass=0.0))
    force = np.tile(sweep(20.0), (3, 1))
    x = simulate_master(tb, force, FS, rng=np.random.default_rng(3))
    log = tmp_path / "rigid.h5"
    write_log(log, {f"t{i}": (force[i], x[i]) for i in range(3)}, sample_rate_hz=FS)
    res = _fit(log, "-o", tmp_path / "m.json")
    model = json.loads((tmp_path / "m.json").read_text())
    reduced = [line for line in res.stdout.splitlines() if line.startswith(("reduced model", "  m = "))]
    assert "a free mass of" in reduced[0] and "k = undetermined" in reduced[1], reduced
    estimate = model["reduced"]["resonance_hz"]
    assert f"{estimate:.4g} Hz" not in res.output  # the undetermined mode's estimate, nowhere
    m = float(re.search(r"m = ([0-9.]+) \+-", reduced[1]).group(1))
    np.testing.assert_allclose(m, 2.5, rtol=0.02)  # the rigid axis's 2.0 + 0.5 kg (fit within 1 %, measured)
    assert not any(name in res.stdout for name in ("motor_mass", "handle_mass", "modes "))


@pytest.mark.slow
def test_emps_unsupported_full_model_prints_its_reason_not_a_table(realdata, tmp_path):
    """EMPS (a real axis without a structural resonance): the rejected two-mass fit had a 10 Hz
    "mode" of +- 8.6 Hz and parameters of +- 100 %; none of it is printed, the reason is."""
    res = _fit(realdata / "emps" / "DATA_EMPS.mat", "--input-column", "vir*gtau", "--output-column", "qm",
               "-o", tmp_path / "m.json")
    full = [line for line in res.stdout.splitlines() if line.startswith("full model")]
    assert len(full) == 1 and "UNSUPPORTED" in full[0] and "no parameters" in full[0], full
    assert not any(name in res.stdout for name in ("motor_mass", "transmission_stiffness", "modes "))
    assert "k = undetermined" in res.stdout and "a free mass of" in res.stdout
