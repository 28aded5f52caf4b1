"""The recorded fixtures in data/ are exactly what the commands in data/README.md produce."""

import re
import shlex

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.io.excitation_file import read_excitation
from sysid.io.logs import read_log
from tests.conftest import DATA, ROOT

README = (DATA / "README.md").read_text()
COMMANDS = re.findall(r"`(teleid (?:excite|record) [^`]+)`", README)


def _output(cmd: str) -> str:
    args = shlex.split(cmd)
    return args[args.index("-o") + 1]


def test_readme_names_a_command_for_each_fixture():
    outputs = {_output(c) for c in COMMANDS}
    assert {"data/paper-sweep.h5", "data/paper-testbed.h5", "data/backlash.h5", "data/realistic-multisine.h5",
            "data/realistic-rig.h5", "data/3-axis-sweep.h5", "data/3-axis-testbed.h5"} <= outputs


def _run(runner, cmd: str, out, excitation=None):
    args = shlex.split(cmd)[1:]
    args[args.index("-o") + 1] = str(out)
    if excitation is not None:
        args[args.index("-e") + 1] = str(excitation)
    r = runner.invoke(cli, args)
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize("name", ["paper-testbed.h5", "backlash.h5", "realistic-rig.h5", "3-axis-testbed.h5"])
def test_fixture_regenerates_identically(tmp_path, name, monkeypatch):
    """The log's record command on the excitation its excite command makes, both as data/README.md
    gives them; the excitation and the log must equal the bundled files sample for sample: the force
    to its rounding (a sweep's phase reaches 1e3 rad, and numpy's SIMD sin rounds its last bit
    differently on another CPU: 5.7e-14 of the amplitude), the quantised output exactly."""
    monkeypatch.chdir(ROOT)
    runner = CliRunner()
    by_output = {_output(c): c for c in COMMANDS}
    record = by_output[f"data/{name}"]
    args = shlex.split(record)
    excitation = args[args.index("-e") + 1]
    new_excitation = tmp_path / excitation.split("/")[-1]
    _run(runner, by_output[excitation], new_excitation)
    old_force = read_excitation(ROOT / excitation).force_n
    np.testing.assert_allclose(read_excitation(new_excitation).force_n, old_force, rtol=0,
                               atol=1e-12 * np.max(np.abs(old_force)))
    _run(runner, record, tmp_path / name, excitation=new_excitation)
    old, new = read_log(DATA / name), read_log(tmp_path / name)
    assert [t.name for t in old.trials] == [t.name for t in new.trials]
    assert old.output_kind == new.output_kind
    for a, b in zip(old.trials, new.trials):
        np.testing.assert_allclose(a.force, b.force, rtol=0, atol=1e-12 * np.max(np.abs(a.force)))
        np.testing.assert_array_equal(a.output, b.output)


def test_fixture_protocol_is_the_papers():
    rec = read_log(DATA / "paper-testbed.h5")
    assert rec.n_trials == 3 and rec.sample_rate_hz == 5000.0
    assert all(len(t) == 15000 for t in rec.trials)  # 3 s at 5 kHz


def test_backlash_testbed_differs_from_default_only_in_backlash_and_friction():
    import json

    a = json.loads((DATA / "testbed.json").read_text())
    b = json.loads((DATA / "testbed-backlash.json").read_text())
    assert b["master"]["backlash"] > 0 and b["master"]["coulomb_friction"] > 0
    for d in (a, b):
        d.pop("name")
        d["master"].pop("backlash")
        d["master"].pop("coulomb_friction")
    assert a == b


def test_realistic_rig_is_the_default_master_behind_a_real_rigs_chain():
    """data/testbed-realistic.json: the default master and hand, a voltage drive (pole), latency,
    an AC-coupled velocity sensor; the log is small, periodic multisine trials at >= 5 kHz."""
    import json

    from sysid.testbed import testbed_from_dict

    a = json.loads((DATA / "testbed.json").read_text())
    b = json.loads((DATA / "testbed-realistic.json").read_text())
    drive, sensor = b.pop("drive"), b.pop("sensor")
    assert drive["pole_hz"] > 0 and 1e-3 <= sensor["latency_s"] <= 1.5e-3
    assert sensor["output_kind"] in ("velocity", "acceleration") and sensor["highpass_hz"] > 0
    for d in (a, b):
        d.pop("name")
    assert a == b
    rec = read_log(DATA / "realistic-rig.h5")
    assert rec.sample_rate_hz >= 5000.0 and rec.n_trials >= 3 and rec.output_kind == sensor["output_kind"]
    assert (DATA / "realistic-rig.h5").stat().st_size < 2e6
    exc = read_excitation(DATA / "realistic-multisine.h5")
    assert exc.attrs["shape"] == "multisine"
    assert np.max(np.abs(exc.force_n)) < testbed_from_dict(json.loads((DATA / "testbed-realistic.json").read_text()))\
        .command_limit()[0]  # recorded without clipping
