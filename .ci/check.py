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
    listed = [f"{f:.3f}" for f in fitted]
    print(f"ok: {model_path} resonances {listed} Hz within {float(rel_tol):.0%} of {testbed_path}")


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


def delay(rc_path, delay_ms, rel_tol):
    """The run was simulated with the communication delay asked for, and its limits are predicted."""
    d = json.loads(open(rc_path).read())
    assert d["comm_delay_ms"] == float(delay_ms), f"simulated delay {d['comm_delay_ms']} ms, asked {delay_ms} ms"
    prediction(rc_path, rel_tol)


def structural(model_path, testbed, rel_tol):
    """The fitted structural (highest) resonance within rel_tol of the testbed's true one."""
    from sysid.io.testbed_file import load_testbed

    truth = load_testbed(testbed).master_model().resonances_hz()[-1]
    fitted = json.loads(open(model_path).read())["full"]["resonances_hz"][-1]
    err = abs(fitted / truth - 1)
    assert err <= float(rel_tol), f"{model_path}: structural resonance {fitted:.3f} Hz is {err:.1%} from {truth:.3f} Hz"
    print(f"ok: {model_path} structural resonance {fitted:.3f} Hz, truth {truth:.3f} Hz ({err:.2%})")


def attenuation_truth(verify_path, model_path, testbed, log_path, rel_tol):
    """verify's data-based attenuation at the mode against |H| / |H - P| from the testbed's truth: H the
    true device as its log measures it (ZOH, drive pole, latency, high-pass; divided by (j w)^n), P
    the prediction verify subtracted, on the log's bins within +-5 % of the mode; no data involved."""
    from sysid.cancellation.filter_design import model_filter
    from sysid.cancellation.verify import MODE_WINDOW, measurement_filter
    from sysid.identification.etfe import etfe_from_recording
    from sysid.io.logs import read_log
    from sysid.io.model_file import load_model
    from sysid.io.testbed_file import load_testbed
    from sysid.sampled import zoh_response

    a = json.loads(open(verify_path).read())["attenuation"]
    tb, model, rec = load_testbed(testbed), load_model(model_path), read_log(log_path)
    fs = rec.sample_rate_hz
    f_bins = etfe_from_recording(rec).f_hz
    f = f_bins[np.abs(f_bins - a["structural_hz"]) <= MODE_WINDOW * a["structural_hz"]]
    n = {"position": 0, "velocity": 1, "acceleration": 2}[rec.output_kind]
    # the testbed's true chain written out here, not taken from teleid's: drive pole, AC coupling
    num, den = tb.master_model().tf()
    if tb.drive is not None and tb.drive.pole_hz is not None:
        den = np.convolve(den, [1.0 / (2 * np.pi * tb.drive.pole_hz), 1.0])
    if tb.sensor is not None and tb.sensor.highpass_hz is not None:
        w = 2 * np.pi * tb.sensor.highpass_hz
        hp = ([1.0, 0.0], [1.0, w]) if tb.sensor.highpass_order == 1 else \
            ([1.0, 0.0, 0.0], [1.0, np.sqrt(2) * w, w * w])
        num, den = np.convolve(num, hp[0]), np.convolve(den, hp[1])
    H = zoh_response(num, den, f, fs, delay_s=tb.sensor.latency_s if tb.sensor else 0.0, output_order=n)
    P = measurement_filter(model, model_filter(model, fs), rec.output_kind).response(f) / (2j * np.pi * f) ** n
    truth = float(np.median(np.abs(H) / np.abs(H - P)))
    data = a["data_at_mode"]
    assert abs(data / truth - 1) <= float(rel_tol), f"data-based {data:.3f} vs {truth:.3f} from the truth"
    print(f"ok: attenuation at the mode: data {data:.3f}, from the testbed's truth {truth:.3f}")


def main(argv):
    cmd, *args = argv
    {"same-log": same_log, "resonances": resonances, "attenuation": attenuation,
     "controller": controller, "prediction": prediction, "delay": delay, "structural": structural,
     "attenuation-truth": attenuation_truth}[cmd](*args)


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except AssertionError as exc:
        print(f"CI check failed: {exc}", file=sys.stderr)
        sys.exit(1)
