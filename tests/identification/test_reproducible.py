"""The same log gives the same MODEL.json: in one process or in two, whatever was fitted before, and
the same structure with its trials in any order (nothing global changes a result)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.identification.etfe import etfe_from_recording, thin_response
from sysid.identification.identify import identify
from sysid.io.logs import read_log, write_log
from sysid.io.model_file import model_document
from sysid.io.recording import Recording
from tests.conftest import DATA, ROOT

LOG = DATA / "realistic-rig.h5"  # a velocity rig behind a drive pole and a latency: a table of 25 rows


def _document(recording) -> str:
    result = identify(thin_response(etfe_from_recording(recording)))
    return json.dumps(model_document(result, provenance={}), sort_keys=True)


def test_a_fit_does_not_depend_on_what_was_fitted_before():
    first = _document(read_log(LOG))
    _document(read_log(DATA / "backlash.h5"))  # another device, another band and table in between
    assert _document(read_log(LOG)) == first


def test_the_trials_in_any_order_give_the_same_model():
    rec = read_log(LOG)
    shuffled = Recording(tuple(reversed(rec.trials)), rec.sample_rate_hz, output_kind=rec.output_kind,
                         attrs=dict(rec.attrs))
    a, b = (identify(thin_response(etfe_from_recording(r))).reduced for r in (rec, shuffled))
    assert a.structure == b.structure and a.verdict == b.verdict
    # the trials' sums in another order round differently: the fit moves by far less than its 1-sigma
    assert abs(a.model.resonance_hz - b.model.resonance_hz) < 1e-3 * a.resonance_uncertainty_hz
    np.testing.assert_allclose(a.chain.delay_s, b.chain.delay_s, rtol=1e-6)


def _normalised(path, out) -> str:
    doc = json.loads(path.read_text())
    doc["provenance"] = {k: v for k, v in doc["provenance"].items() if k not in ("created", "command")}
    return json.dumps(doc, sort_keys=True).replace(str(out), "<out>")


@pytest.mark.slow
def test_one_process_or_two_write_the_same_file(tmp_path):
    runner = CliRunner()
    for name in ("in-process", "again"):
        r = runner.invoke(cli, ["fit", str(LOG), "-o", str(tmp_path / f"{name}.json")])
        assert r.exit_code == 0, r.output
    for name in ("process-1", "process-2"):
        subprocess.run([sys.executable, "-m", "cli.main", "fit", str(LOG), "-o", str(tmp_path / f"{name}.json")],
                       check=True, cwd=ROOT, capture_output=True)
    texts = {name: _normalised(tmp_path / f"{name}.json", tmp_path)
             for name in ("in-process", "again", "process-1", "process-2")}
    assert len(set(texts.values())) == 1, {k: v[:200] for k, v in texts.items()}


@pytest.mark.slow
def test_a_log_in_another_order_writes_the_same_structure(tmp_path):
    rec = read_log(LOG)
    reordered = tmp_path / "reordered.h5"
    trials = rec.trials[1:] + rec.trials[:1]
    write_log(reordered, {t.name: (t.force, t.output) for t in trials}, sample_rate_hz=rec.sample_rate_hz,
              output_kind=rec.output_kind)
    runner = CliRunner()
    docs = []
    for path, out in ((LOG, "a.json"), (reordered, "b.json")):
        r = runner.invoke(cli, ["fit", str(path), "-o", str(tmp_path / out)])
        assert r.exit_code == 0, r.output
        docs.append(json.loads((tmp_path / out).read_text()))
    assert docs[0]["reduced"]["structure"] == docs[1]["reduced"]["structure"]
    assert docs[0]["full"]["structure"] == docs[1]["full"]["structure"]
