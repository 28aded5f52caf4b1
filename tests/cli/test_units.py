"""Units travel: a model, a filter, a testbed and the results carry the units of the log they come
from; where files in different units meet, a command converts with the force constant the user
states (``--force-constant``) or refuses with one line naming both units.

The logs are the paper fixture's trials written as CSVs with the force divided by a force constant:
a current-driven rig logs i = F / k_A [A], a voltage-driven one u = F / k_V [V]. Fitting such a log
is the same least-squares problem with the input scaled, so every parameter of its model is the
newton model's divided by k (m_A = m_N / k_A, in A s^2/m), which the force constant undoes.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.io.logs import read_log, write_csv_trial
from tests.conftest import DATA

K = {"N": 1.0, "A": 2.5, "V": 8.0}  # N per logged unit

# The fits of the scaled logs are one problem scaled: their optimiser stops at a relative cost step
# that moves a parameter by ~1e-6 of itself (tests/test_formats_unchanged.py), so they agree to 1e-5.
REL = 1e-5


def _run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _refusal(res, *units, fix=None):
    """One ``Error:`` line, exit 1, naming every unit of ``units`` ("in A") and the ``fix``."""
    assert res.exit_code == 1, res.output
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith("Error: ") and all(f"in {u}" in line for u in units), line
    assert fix is None or fix in line, line
    return line


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """Per force unit: the CSV logs, the fitted model and its exported filter."""
    d = tmp_path_factory.mktemp("units")
    rec = read_log([DATA / "paper-testbed.h5"])
    out = {}
    for unit, k in K.items():
        logs = []
        for i, tr in enumerate(rec.trials):
            path = d / f"{unit}-{i}.csv"
            write_csv_trial(path, np.arange(tr.force.size) / rec.sample_rate_hz, tr.force / k, tr.output)
            logs.append(path)
        model, filt = d / f"model-{unit}.json", d / f"filter-{unit}.json"
        res = _run("fit", *logs, "--force-unit", unit, "-o", model)
        assert res.exit_code == 0, res.output
        res = _run("export", model, "-o", filt, "--accept-poor")
        assert res.exit_code == 0, res.output
        out[unit] = {"logs": logs, "model": model, "filter": filt, "dir": d}
    return out


@pytest.mark.parametrize("unit", ["A", "V"])
def test_a_model_carries_the_logs_units_and_scales_by_the_force_constant(rig, unit):
    m, n = (json.loads(rig[u]["model"].read_text()) for u in (unit, "N"))
    assert m["units"] == {"position": "m", "force": unit, "mass": f"{unit} s^2/m", "stiffness": f"{unit}/m",
                          "damping": f"{unit} s/m", "frequency": "Hz", "time": "s"}
    for section in ("full", "reduced"):
        for key, value in m[section]["parameters"].items():
            np.testing.assert_allclose(value * K[unit], n[section]["parameters"][key], rtol=REL, err_msg=key)
    f = json.loads(rig[unit]["filter"].read_text())
    assert f["units"] == {"force": unit, "position": "m"} and f["input"] == f"force [{unit}]"
    # the filter from the logged unit to metres is the newton filter times k (x = H_N F = H_N k u)
    np.testing.assert_allclose(f["b"], np.asarray(json.loads(rig["N"]["filter"].read_text())["b"]) * K[unit],
                               rtol=REL)


@pytest.mark.parametrize("unit", ["A", "V"])
def test_fit_testbed_run_controller_converts_with_the_force_constant_or_refuses(rig, unit, tmp_path):
    r, n = rig[unit], rig["N"]
    _refusal(_run("testbed", r["model"], "-o", tmp_path / "t.json"), unit, "N", fix=f"--force-constant N/{unit}")
    assert not (tmp_path / "t.json").exists()
    res = _run("testbed", r["model"], "-o", tmp_path / "t.json", "--force-constant", f"{K[unit]} N/{unit}")
    assert res.exit_code == 0, res.output
    res = _run("testbed", n["model"], "-o", tmp_path / "tn.json")
    assert res.exit_code == 0, res.output
    tb, tn = (json.loads((tmp_path / p).read_text()) for p in ("t.json", "tn.json"))
    assert tb["units"]["mass"] == "kg" and tb["units"]["force"] == "N"
    for section in ("master", "user"):
        for key, value in tn[section].items():
            if isinstance(value, float):
                np.testing.assert_allclose(tb[section][key], value, rtol=REL, err_msg=f"{section}.{key}")
    # a constant for another unit is a usage error
    other = "V" if unit == "A" else "A"
    res = _run("testbed", r["model"], "-o", tmp_path / "x.json", "--force-constant", f"1 N/{other}")
    assert res.exit_code == 2 and f"N/{other}" in res.stderr and unit in res.stderr, res.output

    args = ["run-controller", "--compensators", "standard,cancellation", "--lambda", "4", "--duration", "0.3",
            "--no-price"]
    _refusal(_run(*args, "--filter", r["filter"]), unit, "N")
    res = _run(*args, "--filter", r["filter"], "--force-constant", K[unit], "--json", tmp_path / "a.json")
    assert res.exit_code == 0, res.output
    assert _run(*args, "--filter", n["filter"], "--json", tmp_path / "n.json").exit_code == 0
    a, b = (json.loads((tmp_path / p).read_text()) for p in ("a.json", "n.json"))
    assert a["units"]["force"] == "N"
    np.testing.assert_allclose(a["predicted_lambda_max"]["cancellation"], b["predicted_lambda_max"]["cancellation"],
                               rtol=REL)


def _attenuation(res, path):
    assert res.exit_code == 0, res.output
    return json.loads(path.read_text())


@pytest.mark.parametrize("unit", ["A", "V"])
def test_fit_verify_converts_the_log_or_the_model_or_refuses(rig, unit, tmp_path):
    r, n = rig[unit], rig["N"]
    log, log_n = r["logs"][0], n["logs"][0]
    plain = _attenuation(_run("verify", n["model"], log_n, "--force-unit", "N", "-o", tmp_path / "n.json"),
                         tmp_path / "n.json")
    assert plain["units"]["force"] == "N"
    # a model in N on a log in the other unit: refused, or the log converted to N
    _refusal(_run("verify", n["model"], log, "--force-unit", unit), "N", unit)
    conv = _attenuation(_run("verify", n["model"], log, "--force-unit", unit, "--force-constant", K[unit],
                             "-o", tmp_path / "c.json"), tmp_path / "c.json")
    # a model in the log's own unit: nothing to convert, the same dimensionless attenuation
    own = _attenuation(_run("verify", r["model"], log, "--force-unit", unit, "-o", tmp_path / "o.json"),
                       tmp_path / "o.json")
    assert own["units"]["force"] == unit
    for d in (conv, own):
        for key in ("data_median", "data_at_mode", "model_median"):
            np.testing.assert_allclose(d["attenuation"][key], plain["attenuation"][key], rtol=REL, err_msg=key)
    # the contact loop is in N: a model in A or V needs the constant
    _refusal(_run("verify", r["model"], log, "--force-unit", unit, "--loop", "default"), unit, "N")
    loop = _attenuation(_run("verify", r["model"], log, "--force-unit", unit, "--loop", "default",
                             "--force-constant", K[unit], "-o", tmp_path / "l.json"), tmp_path / "l.json")
    ref = _attenuation(_run("verify", n["model"], log_n, "--force-unit", "N", "--loop", "default",
                            "-o", tmp_path / "ln.json"), tmp_path / "ln.json")
    np.testing.assert_allclose(loop["stability"]["lambda_max_cancellation"],
                               ref["stability"]["lambda_max_cancellation"], rtol=REL)
    # two non-newton units never meet
    other = "V" if unit == "A" else "A"
    _refusal(_run("verify", rig[other]["model"], log, "--force-unit", unit), unit, other)


def test_a_constant_that_converts_nothing_is_a_usage_error(rig, tmp_path):
    n = rig["N"]
    for args in (["fit", *n["logs"], "-o", tmp_path / "m.json"], ["verify", n["model"], n["logs"][0]],
                 ["testbed", n["model"], "-o", tmp_path / "t.json"]):
        res = _run(*args, "--force-constant", "2.5")
        assert res.exit_code == 2 and "force constant" in res.stderr.lower() or "--force-constant" in res.stderr, \
            res.output


def test_the_header_and_the_etfe_name_the_models_units(rig, tmp_path):
    r = rig["A"]
    res = _run("export", r["model"], "-o", tmp_path / "f.json", "--c-header", tmp_path / "a.h", "--accept-poor")
    assert res.exit_code == 0, res.output
    header = (tmp_path / "a.h").read_text()
    assert "[A]" in header and "A s^2/m" in header and " kg" not in header and "[N]" not in header
    res = _run("fit", *r["logs"], "--force-unit", "A", "-o", tmp_path / "m.json", "--etfe-out", tmp_path / "e.h5")
    assert res.exit_code == 0, res.output
    import h5py

    with h5py.File(tmp_path / "e.h5") as h5:
        assert h5.attrs["force_unit"] == "A" and h5["response"].attrs["unit"] == "m/A"
        assert h5["input_power"].attrs["unit"] == "A^2"


def test_a_testbed_in_other_units_is_refused(tmp_path):
    d = json.loads((DATA / "testbed.json").read_text())
    d["units"] = {"force": "A"}
    (tmp_path / "tb.json").write_text(json.dumps(d))
    _refusal(_run("run-controller", "--testbed", tmp_path / "tb.json", "--lambda", "2"), "A", "N")
