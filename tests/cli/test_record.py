"""``teleid record`` on a testbed with a measurement chain, and its saturation warning."""

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.io.excitation_file import Excitation, write_excitation
from sysid.io.logs import read_log
from sysid.simulated_rig import rig_from_testbed, simulate_rig
from sysid.testbed import DEFAULT_TESTBED, testbed_from_dict

CHAIN = {"drive": {"pole_hz": 300.0, "saturation": 5.0},
         "sensor": {"output_kind": "acceleration", "latency_s": 1e-3, "highpass_hz": 1.0, "noise": 1e-3}}


@pytest.fixture
def chain_testbed(tmp_path):
    path = tmp_path / "tb.json"
    path.write_text(json.dumps(DEFAULT_TESTBED.to_dict() | CHAIN | {"name": "chain"}))
    return path


def _excitation(tmp_path, peak):
    force = peak * np.sin(2 * np.pi * 12.5 * np.arange(2000) / 5000.0)  # sample 100 is the crest: sin(pi/2) = 1
    path = tmp_path / f"exc-{peak:g}.h5"
    write_excitation(path, Excitation(force_n=force, sample_rate_hz=5000.0))
    return path, force


def test_record_plays_on_the_chain_and_logs_the_sensor(tmp_path, chain_testbed):
    exc, force = _excitation(tmp_path, 2.0)
    out = tmp_path / "log.h5"
    r = CliRunner().invoke(cli, ["record", "-e", str(exc), "-o", str(out), "--testbed", str(chain_testbed),
                                 "--trials", "2", "--seed", "4"])
    assert r.exit_code == 0, r.output
    assert r.stderr == ""  # 2 N is below the drive's 5 N
    assert ("measured through a 300 Hz drive pole, 1 ms latency, an acceleration sensor AC-coupled at 1 Hz (order 1)"
            in r.stdout)
    rec = read_log(out)
    assert rec.output_kind == "acceleration" and rec.n_trials == 2
    tb = testbed_from_dict(json.loads(chain_testbed.read_text()))
    expected = simulate_rig(rig_from_testbed(tb), np.tile(force, (2, 1)), 5000.0, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(np.stack([t.output for t in rec.trials]), expected)
    np.testing.assert_array_equal(rec.trials[0].force, force)


def test_record_warns_before_clipping_and_logs_the_commanded_force(tmp_path, chain_testbed):
    exc, force = _excitation(tmp_path, 7.0)
    out = tmp_path / "log.h5"
    r = CliRunner().invoke(cli, ["record", "-e", str(exc), "-o", str(out), "--testbed", str(chain_testbed)])
    assert r.exit_code == 0, r.output
    assert r.stderr == (
        "warning: the excitation's peak 7 N exceeds drive.saturation = 5 N; the drive will clip it and the log "
        "records the commanded force, not the clipped one, so the saturation shows only in the response\n")
    rec = read_log(out)
    np.testing.assert_array_equal(rec.trials[0].force, force)  # the command, not the clipped force
    # the response is the clipped command's: a 7 N and a 5 N command give the same record
    exc5 = tmp_path / "exc5.h5"
    write_excitation(exc5, Excitation(force_n=np.clip(force, -5.0, 5.0), sample_rate_hz=5000.0))
    r5 = CliRunner().invoke(cli, ["record", "-e", str(exc5), "-o", str(tmp_path / "l5.h5"), "--testbed",
                                  str(chain_testbed)])
    assert r5.exit_code == 0 and r5.stderr == ""
    # read_log would refuse the flat-topped 5 N command as a clipped drive (sysid.io.saturation): read it raw
    with h5py.File(tmp_path / "l5.h5", "r") as h5:
        np.testing.assert_array_equal(rec.trials[0].output, h5["trials/trial-001"][rec.output_kind][()])


def test_record_warns_about_the_masters_force_limit_too(tmp_path):
    exc, _ = _excitation(tmp_path, 25.0)
    r = CliRunner().invoke(cli, ["record", "-e", str(exc), "-o", str(tmp_path / "log.h5"), "--trials", "1"])
    assert r.exit_code == 0, r.output
    assert r.stderr.startswith("warning: the excitation's peak 25 N exceeds master.force_limit = 20 N; ")
    assert r.stderr.count("\n") == 1


def test_record_refuses_a_position_plot_of_another_output(tmp_path, chain_testbed):
    exc, _ = _excitation(tmp_path, 1.0)
    r = CliRunner().invoke(cli, ["record", "-e", str(exc), "-o", str(tmp_path / "log.h5"), "--testbed",
                                 str(chain_testbed), "--plot", str(tmp_path / "p.png")])
    assert r.exit_code == 2 and "testbed 'chain' logs acceleration" in r.output
    assert not (tmp_path / "log.h5").exists()
