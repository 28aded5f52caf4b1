"""Checks of CI's end-to-end run: each subcommand exits 1 with a message when a result is wrong."""

import json
import sys

import numpy as np


def same_log(a, b):
    from sysid.io.logs import read_log

    ra, rb = read_log(a), read_log(b)
    assert ra.n_trials == rb.n_trials, "trial count differs"
    for ta, tb in zip(ra.trials, rb.trials):
        np.testing.assert_array_equal(ta.output, tb.output, err_msg=f"{ta.name} differs")
    print(f"ok: {b} reproduces {a} exactly")


def resonances(model_path, testbed_path, rel_tol):
    from sysid.io.testbed_file import load_testbed

    truth = load_testbed(testbed_path).master_model().resonances_hz()
    fitted = json.loads(open(model_path).read())["full"]["resonances_hz"]
    assert len(fitted) == len(truth), f"{model_path}: {len(fitted)} resonances, truth has {len(truth)}"
    for f, t in zip(fitted, truth):
        err = abs(f / t - 1)
        assert err <= float(rel_tol), f"{model_path}: resonance {f:.3f} Hz is {err:.1%} from {t:.3f} Hz"
    print(f"ok: {model_path} resonances {['%.3f' % f for f in fitted]} Hz within {float(rel_tol):.0%} of {testbed_path}")


def attenuation(verify_path):
    a = json.loads(open(verify_path).read())["attenuation"]
    data, model = a["data_at_mode"], a["model_at_mode"]
    assert data >= 3, f"data-based attenuation at the structural mode {data:.2f} < 3"
    assert abs(model / data - 1) <= 0.2, f"model-based {model:.2f} is not within 20 % of data-based {data:.2f}"
    print(f"ok: attenuation at the mode: data {data:.2f}, model {model:.2f}")


def controller(rc_path):
    lim = json.loads(open(rc_path).read())["lambda_max"]
    std, can = lim["standard"], lim["cancellation"]
    assert 4 <= std <= 6, f"standard lambda_max {std} is outside the paper's 4-6"
    assert can >= 3 * std, f"cancellation lambda_max {can} is below 3x the standard's {std}"
    print(f"ok: lambda_max standard {std}, cancellation {can} ({can / std:.1f}x)")


def prediction(rc_path, rel_tol):
    d = json.loads(open(rc_path).read())
    for comp, sim in d["lambda_max"].items():
        pred = d["predicted_lambda_max"][comp]
        assert sim is not None and pred is not None, f"{comp}: no limit found (sim {sim}, predicted {pred})"
        err = abs(sim / pred - 1)
        assert err <= float(rel_tol), f"{comp}: simulated {sim} vs predicted {pred:.2f} ({err:.0%})"
    print("ok: simulated and predicted limits agree: " + ", ".join(
        f"{c} {d['lambda_max'][c]} / {d['predicted_lambda_max'][c]:.1f}" for c in d["lambda_max"]))


def main(argv):
    cmd, *args = argv
    {"same-log": same_log, "resonances": resonances, "attenuation": attenuation,
     "controller": controller, "prediction": prediction}[cmd](*args)


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except AssertionError as exc:
        print(f"CI check failed: {exc}", file=sys.stderr)
        sys.exit(1)
