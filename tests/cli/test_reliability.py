"""Every command survives the catalogue of bad inputs with a clean one-line error.

For each command and each kind of input it reads, a bad file (or value) is put in that slot while
the other inputs are good. The command must exit with status 1 (2 for a usage error: a file that
does not exist, a value out of range), print one line ``Error: ...`` naming the file at fault, show
no traceback, and create no output file.
"""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.io.logs import read_log, write_csv_trial, write_log
from tests.conftest import DATA

RUNNER = CliRunner()
HAS_CONTROLLER = cli.get_command(None, "run-controller") is not None


def _run(args):
    return RUNNER.invoke(cli, args)


@pytest.fixture(scope="module")
def good(tmp_path_factory, paper_model, paper_filter):
    """Good inputs of every kind: a log, a model and a filter made from it, the testbed, the sweep."""
    d = tmp_path_factory.mktemp("good")
    log = d / "log.h5"
    shutil.copy(DATA / "paper-testbed.h5", log)
    shutil.copy(paper_model, d / "model.json")
    shutil.copy(paper_filter, d / "filter.json")
    rec = read_log(log)
    t = np.arange(len(rec.trials[0])) / rec.sample_rate_hz
    write_csv_trial(d / "log.csv", t, rec.trials[0].force, rec.trials[0].output)
    shutil.copy(DATA / "testbed.json", d / "testbed.json")
    shutil.copy(DATA / "paper-sweep.h5", d / "sweep.h5")
    return {"log": log, "csv": d / "log.csv", "model": d / "model.json", "filter": d / "filter.json",
            "testbed": d / "testbed.json", "excitation": d / "sweep.h5"}


# ------------------------------------------------------------------------------ bad-file factories


def _raw_log(path, mutate=None, n=15000, fs=5000.0):
    attrs = {"schema": "teleid-log", "schema_version": 1, "sample_rate_hz": fs, "position_unit": "m",
             "force_unit": "N"}
    rng = np.random.default_rng(0)
    datasets = {"force": rng.standard_normal(n), "position": 1e-4 * rng.standard_normal(n)}
    if mutate:
        mutate(attrs, datasets)
    with h5py.File(path, "w") as h5:
        for k, v in attrs.items():
            h5.attrs[k] = v
        g = h5.create_group("trials/a")
        for k, v in datasets.items():
            g.create_dataset(k, data=v)
    return path


def _truncated(good_path, path):
    data = good_path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    return path


def _common_file_cases(suffix):
    return {
        "missing file": lambda g, p: p,  # never created
        "empty file": lambda g, p: (p.write_bytes(b""), p)[1],
        "random bytes": lambda g, p: (p.write_bytes(np.random.default_rng(1).bytes(2048)), p)[1],
    }


LOG_H5_CASES = {
    **_common_file_cases(".h5"),
    "truncated hdf5": lambda g, p: _truncated(g["log"], p),
    "wrong schema": lambda g, p: _raw_log(p, lambda a, d: a.__setitem__("schema", "other")),
    "missing schema": lambda g, p: _raw_log(p, lambda a, d: a.pop("schema")),
    "missing dataset": lambda g, p: _raw_log(p, lambda a, d: d.pop("position")),
    "2-D dataset": lambda g, p: _raw_log(p, lambda a, d: d.__setitem__("force", np.ones((15000, 2)))),
    "different lengths": lambda g, p: _raw_log(p, lambda a, d: d.__setitem__("position", np.ones(14000))),
    "nan samples": lambda g, p: _raw_log(p, lambda a, d: d["position"].__setitem__(100, np.nan)),
    "infinite samples": lambda g, p: _raw_log(p, lambda a, d: d["force"].__setitem__(7, np.inf)),
    "too few samples": lambda g, p: _raw_log(p, n=50),
    "all-zero force": lambda g, p: _raw_log(p, lambda a, d: d.__setitem__("force", np.zeros(15000))),
}


def _csv_text(p, header="time,force,position", n=15000, edit=None):
    t = np.arange(n) / 5000.0
    rows = [header] + [f"{a!r},{np.sin(0.3 * i)!r},{1e-4 * np.cos(0.2 * i)!r}" for i, a in enumerate(t.tolist())]
    rows = [r.replace("np.float64(", "").replace(")", "") for r in rows]
    if edit:
        edit(rows)
    p.write_text("\n".join(rows) + "\n")
    return p


LOG_CSV_CASES = {
    "missing column": lambda g, p: _csv_text(p, header="time,force,speed"),
    "non-numeric cell": lambda g, p: _csv_text(p, edit=lambda r: r.__setitem__(50, "0.0098,abc,0.0")),
    "nan cell": lambda g, p: _csv_text(p, edit=lambda r: r.__setitem__(50, f"{49 / 5000.0!r},nan,0.0")),
    "non-uniform time": lambda g, p: _csv_text(p, edit=lambda r: r.__setitem__(50, f"{49.5 / 5000.0!r},0.1,0.0")),
    "decreasing time": lambda g, p: _csv_text(p, edit=lambda r: r.__setitem__(50, "0.0,0.1,0.0")),
    "too few samples": lambda g, p: _csv_text(p, n=40),
    "all-zero force": lambda g, p: (p.write_text("time,force,position\n" + "\n".join(
        f"{i / 5000.0!r},0.0,{1e-4 * np.sin(i / 10.0)!r}" for i in range(15000))), p)[1],
}


def _json_file(p, obj_or_text):
    p.write_text(obj_or_text if isinstance(obj_or_text, str) else json.dumps(obj_or_text))
    return p


def _edited(src, edit):
    def make(g, p):
        d = json.loads(g[src].read_text())
        edit(d)
        return _json_file(p, d)
    return make


def _json_cases(src, section, key):
    """JSON-file cases; ``section.key`` is a parameter that must be a positive number."""
    return {
        **_common_file_cases(".json"),
        "malformed json": lambda g, p: _json_file(p, '{"schema": "teleid-'),
        "not an object": lambda g, p: _json_file(p, "[1, 2, 3]"),
        "wrong schema": _edited(src, lambda d: d.__setitem__("schema", "something-else")),
        "missing schema": _edited(src, lambda d: d.pop("schema", None)),
        "missing parameter": _edited(src, lambda d: _at(d, section).pop(key)),
        "negative parameter": _edited(src, lambda d: _at(d, section).__setitem__(key, -1.0)),
        "zero parameter": _edited(src, lambda d: _at(d, section).__setitem__(key, 0.0)),
        "non-numeric parameter": _edited(src, lambda d: _at(d, section).__setitem__(key, "heavy")),
        "nan parameter": lambda g, p: _json_file(p, g[src].read_text().replace(
            json.dumps(_at(json.loads(g[src].read_text()), section)[key]), "NaN", 1)),
    }


def _at(d, dotted):
    for part in dotted.split("."):
        d = d[part]
    return d


MODEL_CASES = _json_cases("model", "reduced.parameters", "mass")
MODEL_CASES["full-model negative stiffness"] = _edited(
    "model", lambda d: d["full"]["parameters"].__setitem__("transmission_stiffness", -5.0))
TESTBED_CASES = _json_cases("testbed", "master", "motor_mass")
# The testbed contract names its sections, not a schema key: files other tools write may
# omit it, so only a wrong schema is refused.
del TESTBED_CASES["missing schema"]
TESTBED_CASES["negative slave gain"] = _edited("testbed", lambda d: d["slave"].__setitem__("kp", -100.0))
# A loop file (fit --loop, verify --loop) is read for its slave, wall and loop; its master is ignored.
LOOP_CASES = _json_cases("testbed", "slave", "kp")
del LOOP_CASES["missing schema"]
LOOP_CASES["missing loop section"] = _edited("testbed", lambda d: d.pop("environment"))
FILTER_CASES = {k: v for k, v in _json_cases("filter", "", "b").items() if "parameter" not in k}
FILTER_CASES["poles outside unit circle"] = _edited("filter", lambda d: d.update(a=[1.0, -2.5, 1.5625], sos=None))
FILTER_CASES["missing coefficients"] = _edited("filter", lambda d: d.pop("b"))
FILTER_CASES["a0 not one"] = _edited("filter", lambda d: d.__setitem__("a", [2.0] + d["a"][1:]))
FILTER_CASES["non-numeric coefficient"] = _edited("filter", lambda d: d["b"].__setitem__(0, "x"))
EXCITATION_CASES = {
    **_common_file_cases(".h5"),
    "truncated hdf5": lambda g, p: _truncated(g["excitation"], p),
    "a log, not an excitation": lambda g, p: (shutil.copy(g["log"], p), p)[1],
    "all-zero force": lambda g, p: _excitation(p, np.zeros(15000)),
    "nan force": lambda g, p: _excitation(p, np.r_[np.ones(10), np.nan, np.ones(14989)]),
}


def _excitation(p, force):
    with h5py.File(p, "w") as h5:
        h5.attrs["schema"] = "teleid-excitation"
        h5.attrs["schema_version"] = 1
        h5.attrs["sample_rate_hz"] = 5000.0
        h5["force"] = force
    return p


# Each command: how to build its argument list with one slot replaced. Outputs go to `out`.
def _fit(g, out, log=None, testbed=None):
    args = ["fit", str(log or g["log"]), "-o", str(out / "m.json"), "--etfe-out", str(out / "e.h5"),
            "--plot", str(out / "p.png")]
    return args + (["--loop", str(testbed)] if testbed else [])


def _verify(g, out, log=None, model=None, testbed=None, filt=None):
    args = ["verify", str(model or g["model"]), str(log or g["log"]), "--json", str(out / "v.json"),
            "--plot", str(out / "v.png")]
    args += ["--loop", str(testbed)] if testbed else []
    return args + (["--filter", str(filt)] if filt else [])


def _export(g, out, model=None):
    return ["export", str(model or g["model"]), "-o", str(out / "f.json"), "--c-header", str(out / "f.h")]


def _record(g, out, excitation=None, testbed=None):
    args = ["record", "-e", str(excitation or g["excitation"]), "-o", str(out / "l.h5"), "--trials", "1"]
    return args + (["--testbed", str(testbed)] if testbed else [])


def _controller(g, out, testbed=None, filt=None):
    return ["run-controller", "--testbed", str(testbed or g["testbed"]), "--filter", str(filt or g["filter"]),
            "--lambda", "2", "--duration", "0.5", "-o", str(out / "t.h5"), "--json", str(out / "c.json")]


SLOTS = [
    # (command label, builder, keyword of the slot, suffix of the bad file, cases)
    ("fit", _fit, "log", ".h5", LOG_H5_CASES),
    ("fit", _fit, "log", ".csv", LOG_CSV_CASES),
    ("fit", _fit, "testbed", ".json", LOOP_CASES),
    ("verify", _verify, "log", ".h5", LOG_H5_CASES),
    ("verify", _verify, "log", ".csv", LOG_CSV_CASES),
    ("verify", _verify, "model", ".json", MODEL_CASES),
    ("verify", _verify, "testbed", ".json", LOOP_CASES),
    ("verify", _verify, "filt", ".json", FILTER_CASES),
    ("export", _export, "model", ".json", MODEL_CASES),
    ("record", _record, "excitation", ".h5", EXCITATION_CASES),
    ("record", _record, "testbed", ".json", TESTBED_CASES),
    ("run-controller", _controller, "testbed", ".json", TESTBED_CASES),
    ("run-controller", _controller, "filt", ".json", FILTER_CASES),
]
PARAMS = [
    pytest.param(builder, slot, suffix, cases[name], id=f"{cmd}-{slot}{suffix}-{name}",
                 marks=[pytest.mark.skipif(cmd == "run-controller" and not HAS_CONTROLLER,
                                           reason="run-controller not built")])
    for cmd, builder, slot, suffix, cases in SLOTS
    for name in cases
]


def _assert_clean_error(result, out, must_name=None, status=1):
    """One line ``Error: ...``, exit 1 for bad data or 2 for a usage error (a missing file named on
    the command line is one)."""
    text = result.output.strip()
    assert result.exit_code in (status, 2), f"exit {result.exit_code}: {result.output}"
    assert "Traceback" not in result.output
    lines = text.splitlines()
    last = lines[-1]
    assert last.startswith("Error: "), text
    assert len(lines) == 1, f"more than one line: {text}"
    if must_name is not None:
        assert str(must_name) in last or must_name.name in last, last
    assert not list(out.iterdir()), f"outputs written: {list(out.iterdir())}"


@pytest.mark.parametrize("builder, slot, suffix, make", PARAMS)
def test_bad_input_gives_clean_error_and_no_output(tmp_path, good, builder, slot, suffix, make):
    bad = make(good, tmp_path / f"bad{suffix}")
    out = tmp_path / "out"
    out.mkdir()
    result = _run(builder(good, out, **{slot: bad}))
    _assert_clean_error(result, out, must_name=bad)


def _two_rate_logs(tmp_path):
    a = _raw_log(tmp_path / "a.h5")
    b = _raw_log(tmp_path / "b.h5", fs=4000.0)
    return a, b


@pytest.mark.parametrize("command", ["fit", "verify"])
def test_trials_at_different_rates(tmp_path, good, command):
    a, b = _two_rate_logs(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    args = _fit(good, out, log=a) if command == "fit" else _verify(good, out, log=a)
    args.insert(args.index(str(a)) + 1, str(b))
    _assert_clean_error(_run(args), out, must_name=b)


BAND_CASES = {"lo >= hi": ["80", "40"], "lo == hi": ["50", "50"], "above nyquist": ["100", "3000"],
              "negative": ["-5", "50"]}


@pytest.mark.parametrize("command", ["fit", "verify"])
@pytest.mark.parametrize("band", sorted(BAND_CASES))
def test_bad_band(tmp_path, good, command, band):
    out = tmp_path / "out"
    out.mkdir()
    args = (_fit if command == "fit" else _verify)(good, out) + ["--band", *BAND_CASES[band]]
    result = _run(args)
    assert result.exit_code in (1, 2), result.output
    _assert_clean_error(result, out, status=result.exit_code)
    assert "band" in result.output.lower()


def test_excite_bad_values_clean(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for args in (["--f-start", "0"], ["--duration", "0.001"], ["--rate", "-5"], ["--f-stop", "2600"]):
        _assert_clean_error(_run(["excite", "-o", str(out / "e.h5"), *args]), out)


def test_fit_on_data_without_a_response_says_why_with_a_hint(tmp_path):
    """Position unrelated to the force (pure noise): no trustworthy bins; the fit refuses with the
    reason and a hint, and writes nothing."""
    rng = np.random.default_rng(5)
    log = tmp_path / "noise.h5"
    write_log(log, {f"t{i}": (rng.standard_normal(15000), 1e-5 * rng.standard_normal(15000)) for i in range(3)},
              sample_rate_hz=5000.0)
    out = tmp_path / "out"
    out.mkdir()
    r = _run(["fit", str(log), "-o", str(out / "m.json")])
    _assert_clean_error(r, out, must_name=log)
    assert "hint:" in r.output and "excitation" in r.output
