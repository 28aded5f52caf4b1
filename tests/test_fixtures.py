"""The recorded fixtures in data/ are exactly what the commands in data/README.md produce."""

import re
import shlex

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.io.logs import read_log
from tests.conftest import DATA, ROOT

README = (DATA / "README.md").read_text()
COMMANDS = re.findall(r"`(teleid (?:excite|record) [^`]+)`", README)


def test_readme_names_a_command_for_each_fixture():
    outputs = {shlex.split(c)[shlex.split(c).index("-o") + 1] for c in COMMANDS}
    assert {"data/paper-sweep.h5", "data/paper-testbed.h5", "data/backlash.h5"} <= outputs


@pytest.mark.parametrize("name", ["paper-testbed.h5", "backlash.h5"])
def test_fixture_regenerates_identically(tmp_path, name, monkeypatch):
    monkeypatch.chdir(ROOT)
    runner = CliRunner()
    for cmd in COMMANDS:
        args = shlex.split(cmd)[1:]
        out = args[args.index("-o") + 1]
        if not out.endswith(name) and not out.endswith("paper-sweep.h5"):
            continue
        new = tmp_path / out.split("/")[-1]
        args[args.index("-o") + 1] = str(new)
        if "-e" in args:
            args[args.index("-e") + 1] = str(tmp_path / "paper-sweep.h5")
        r = runner.invoke(cli, args)
        assert r.exit_code == 0, r.output
    old, new = read_log(DATA / name), read_log(tmp_path / name)
    assert [t.name for t in old.trials] == [t.name for t in new.trials]
    for a, b in zip(old.trials, new.trials):
        np.testing.assert_array_equal(a.force, b.force)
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
