"""The generated C99 header: compiles cleanly, matches scipy.signal.lfilter, comments are inert."""

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.signal import lfilter

from cli.main import cli
from sysid.cancellation.filter_design import discretize_reduced
from sysid.io.c_header import c_header, comment_safe
from sysid.io.model_file import model_dict
from sysid.models import ReducedModel
from sysid.sampled import DiscreteFilter
from sysid.testbed import DEFAULT_TESTBED

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2"]

DRIVER = r"""
#include <stdio.h>
#include "cancel.h"

int main(void)
{
    teleid_cancel_t f;
    double x;
    teleid_cancel_init(&f);
    while (scanf("%lf", &x) == 1) {
        printf("%.17g\n", teleid_cancel_step(&f, x));
    }
    return 0;
}
"""


def truth_reduced() -> ReducedModel:
    full = DEFAULT_TESTBED.master_model()
    m = full.motor_mass
    k = m * (2 * np.pi * full.resonances_hz()[-1]) ** 2
    return ReducedModel(mass=m, damping=2 * 0.05 * np.sqrt(k * m), stiffness=k)


def build(tmp_path: Path, header: str, driver: str = DRIVER, extra=()) -> Path:
    (tmp_path / "cancel.h").write_text(header)
    (tmp_path / "driver.c").write_text(driver)
    exe = tmp_path / "driver"
    proc = subprocess.run([CC, *STRICT, *extra, "-o", str(exe), str(tmp_path / "driver.c")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return exe


def run_driver(exe: Path, force: np.ndarray) -> np.ndarray:
    text = "\n".join(repr(float(v)) for v in force) + "\n"
    proc = subprocess.run([str(exe)], input=text, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return np.array([float(v) for v in proc.stdout.split()])


@needs_cc
@pytest.mark.parametrize("prewarp_hz", [None, 72.0])
def test_header_matches_lfilter_on_random_force(tmp_path, rng, prewarp_hz):
    tf = discretize_reduced(truth_reduced(), 5000.0, prewarp_hz=prewarp_hz)
    exe = build(tmp_path, c_header(tf, model_source="MODEL.json", provenance={"command": "export"}))
    force = rng.standard_normal(5000) * 2.0
    got = run_driver(exe, force)
    ref = lfilter(tf.b, tf.a, force)
    assert got.shape == ref.shape
    # Required: 1e-12 relative. %.17g and repr() round-trip doubles exactly, and the header uses
    # lfilter's order of operations, so the only slack is in the compiler's floating-point contraction.
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@needs_cc
def test_header_of_a_higher_order_filter_uses_its_loop(tmp_path, rng):
    # A fourth-order filter (two biquads) exercises the middle-delay loop the biquad does not.
    from scipy.signal import butter

    b, a = butter(4, 0.1)
    exe = build(tmp_path, c_header(DiscreteFilter(b, a, 1000.0)))
    force = rng.standard_normal(3000)
    ref = lfilter(b, a, force)
    # Same tolerance and reason as above.
    np.testing.assert_allclose(run_driver(exe, force), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_coefficients_are_printed_to_round_trip():
    tf = discretize_reduced(truth_reduced(), 5000.0)
    text = c_header(tf)
    for v in [*tf.b, *tf.a]:
        assert repr(float(v)) in text
    line = next(s for s in text.splitlines() if "static const double b[" in s)
    values = [float(x) for x in line.split("{")[1].split("}")[0].split(",")]
    assert values == tf.b.tolist()


def test_header_has_no_includes_and_no_allocation():
    text = c_header(discretize_reduced(truth_reduced(), 5000.0))
    code = text.split("*/", 1)[1]  # below the comment block
    assert "#include" not in code
    for word in ("malloc", "calloc", "free(", "printf", "math.h"):
        assert word not in code
    assert "typedef struct" in code and "teleid_cancel_t;" in code
    assert "static inline void teleid_cancel_init(teleid_cancel_t *f)" in code
    assert "static inline double teleid_cancel_step(teleid_cancel_t *f, double force)" in code


HOSTILE = 'evil */ int injected = 1; /* \n#define teleid_cancel_step oops\r\n??/ \\ \x00 é'


def test_comment_sanitiser_neutralises_comment_terminators_and_newlines():
    s = comment_safe(HOSTILE)
    assert "*/" not in s and "/*" not in s and "\n" not in s and "\r" not in s and "??" not in s
    assert "\\" not in s and all(0x20 <= ord(c) < 0x7F for c in s)
    assert "evil" in s  # still informative
    assert comment_safe("*" * 3 + "//" + "*/" * 5).count("*/") == 0


@needs_cc
def test_hostile_names_cannot_inject_code(tmp_path, rng):
    tf = discretize_reduced(truth_reduced(), 5000.0)
    header = c_header(tf, model_source=HOSTILE + ".json", provenance={"model": HOSTILE, HOSTILE: "x"})
    # The comment block closes exactly once, at its end, and nothing injected reaches the code.
    comment, code = header.split("*/", 1)
    assert "/*" not in comment[2:]
    assert "injected" not in code and "oops" not in code
    # A driver that would fail to compile if `injected` were defined, or if the step were redefined.
    driver = DRIVER.replace("int main(void)", "int injected(void) { return 0; }\nint main(void)")
    exe = build(tmp_path, header, driver, extra=["-Wno-unused-function"])
    force = rng.standard_normal(100)
    ref = lfilter(tf.b, tf.a, force)
    np.testing.assert_allclose(run_driver(exe, force), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@needs_cc
def test_export_cli_writes_a_header_that_compiles(tmp_path, rng):
    d = model_dict(DEFAULT_TESTBED.master_model(), truth_reduced(), sample_rate_hz=5000.0, reduced_verdict="good")
    weird_dir = tmp_path / "we*"  # the path then contains "*/" and a newline
    weird_dir.mkdir()
    model = weird_dir / "model\n#error injected.json"
    model.write_text(json.dumps(d))
    out, hdr = tmp_path / "f.json", tmp_path / "cancel.h"
    res = CliRunner().invoke(cli, ["export", str(model), "-o", str(out), "--c-header", str(hdr),
                                   "--prefix", "teleid_cancel"])
    assert res.exit_code == 0, res.output
    text = hdr.read_text()
    assert "we* /model #error injected.json" in text
    assert "5000.0 Hz" in text and "prewarp: none" in text and "m = 0.12 kg" in text
    exe = build(tmp_path, text)
    coeffs = json.loads(out.read_text())
    force = rng.standard_normal(500)
    ref = lfilter(coeffs["b"], coeffs["a"], force)
    np.testing.assert_allclose(run_driver(exe, force), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


# ------------------------------------------------------------------- headers that coexist, float

TWO_AXES = r"""
#include <stdio.h>
#include "axis_x.h"
#include "axis-y.h"

int main(void)
{
    axis_x_t fx;
    axis_y_t fy;
    double x;
    axis_x_init(&fx);
    axis_y_init(&fy);
    while (scanf("%lf", &x) == 1) {
        printf("%.17g %.17g\n", axis_x_step(&fx, x), axis_y_step(&fy, -x));
    }
    return AXIS_X_ORDER + AXIS_Y_ORDER == 2 + AXIS_Y_ORDER ? 0 : 1;
}
"""


def _model_file(path: Path, reduced: ReducedModel, **kw) -> Path:
    path.write_text(json.dumps(model_dict(None, reduced, sample_rate_hz=5000.0, reduced_verdict="good", **kw)))
    return path


@needs_cc
def test_two_headers_with_different_prefixes_compile_together_and_each_runs_its_own_filter(tmp_path, rng):
    """Two axes in one program: with one name for everything, the second header would be
    skipped by its include guard and the second axis would run the first axis's coefficients."""
    from sysid.chain import Chain, Delay, DrivePole

    x_model = _model_file(tmp_path / "x.json", truth_reduced())
    y_model = _model_file(tmp_path / "y.json", ReducedModel(0.3, 8.0, 9.0e4),
                          reduced_chain=Chain((DrivePole(300.0), Delay(0.9e-3))))
    for model, name in ((x_model, "axis_x"), (y_model, "axis-y")):
        res = CliRunner().invoke(cli, ["export", str(model), "-o", str(tmp_path / f"{name}.json"),
                                       "--c-header", str(tmp_path / f"{name}.h")])
        assert res.exit_code == 0, res.output
    assert "#define AXIS_Y_H" in (tmp_path / "axis-y.h").read_text()  # the default prefix: the file's name
    (tmp_path / "two.c").write_text(TWO_AXES)
    exe = tmp_path / "two"
    proc = subprocess.run([CC, *STRICT, "-I", str(tmp_path), "-o", str(exe), str(tmp_path / "two.c")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    force = rng.standard_normal(3000)
    out = subprocess.run([str(exe)], input="\n".join(repr(float(v)) for v in force) + "\n", capture_output=True,
                         text=True, timeout=60)
    got = np.array([[float(v) for v in line.split()] for line in out.stdout.splitlines()])
    for col, name, sign in ((0, "axis_x", 1.0), (1, "axis-y", -1.0)):
        d = json.loads((tmp_path / f"{name}.json").read_text())
        ref = lfilter(d["b"], d["a"], sign * force)
        # Same tolerance and reason as test_header_matches_lfilter_on_random_force.
        np.testing.assert_allclose(got[:, col], ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    assert json.loads((tmp_path / "axis-y.json").read_text())["method"] == "zoh"


@needs_cc
def test_float_header_deviates_from_double_by_no_more_than_it_prints(tmp_path, rng):
    model = _model_file(tmp_path / "m.json", truth_reduced())
    res = CliRunner().invoke(cli, ["export", str(model), "-o", str(tmp_path / "f.json"), "--c-header",
                                   str(tmp_path / "cancel.h"), "--prefix", "teleid_cancel", "--c-type", "float"])
    assert res.exit_code == 0, res.output
    text = (tmp_path / "cancel.h").read_text()
    assert "static inline float teleid_cancel_step(teleid_cancel_t *f, float force)" in text
    line = next(s for s in text.splitlines() if "Worst deviation from the double filter" in s)
    printed = float(line.split(": ")[1].split(" ")[0])
    assert f"worst deviation {line.split(': ')[1].split(' ')[0]} per unit rms" in res.output
    d = json.loads((tmp_path / "f.json").read_text())
    exe = build(tmp_path, text)
    # A force like the one the figure was computed on (white, 1 N rms), shorter and of another seed:
    # its worst deviation must not exceed the printed worst case of the longer sequence.
    force = rng.standard_normal(20000)
    dev = np.max(np.abs(run_driver(exe, force) - lfilter(d["b"], d["a"], force)))
    assert 0 < dev <= printed
    # and the float arithmetic is really float: far coarser than the double header's 1e-12.
    assert dev > 1e-7 * np.abs(lfilter(d["b"], d["a"], force)).max()


def test_prefix_from_the_file_name_and_refused_prefixes():
    from sysid.errors import ParameterError
    from sysid.io.c_header import c_prefix, check_prefix

    assert c_prefix("teleid_cancel.h") == "teleid_cancel"
    assert c_prefix("Axis-2 left.h") == "axis_2_left"
    assert c_prefix("3dof.h") == "h_3dof"
    for bad in ("2x", "a-b", "", "x" * 64):
        with pytest.raises(ParameterError, match="not a C identifier"):
            check_prefix(bad)


@needs_cc
def test_the_readme_c_example_feeds_the_filter_the_force_applied_this_tick(tmp_path, rng):
    """README's C example compiles with a header of that prefix, and its filter sees the command of
    LOOP_DELAY ticks ago (the force the motor applies this tick), not this tick's."""
    import re

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    example = re.search(r"```c\n(#include \"axis_x.h\".*?)```", readme, re.S).group(1)
    tf = discretize_reduced(truth_reduced(), 5000.0)
    (tmp_path / "axis_x.h").write_text(c_header(tf, prefix="axis_x"))
    driver = example + r"""
#include <stdio.h>
int main(void)
{
    double f_slave, x, f_cmd;
    servo_start();
    while (scanf("%lf", &f_slave) == 1) {
        x = servo_tick(0.0, f_slave, 1.0, 1.0, &f_cmd);
        printf("%.17g\n", -x); /* x_measured = 0: -x_cmd is the filter's output */
    }
    return 0;
}
"""
    exe = build(tmp_path, (tmp_path / "axis_x.h").read_text(), driver.replace('"axis_x.h"', '"cancel.h"'))
    f_slave = rng.standard_normal(500)
    applied = np.concatenate([[0.0], -f_slave[:-1]])  # lambda = 1, one tick of delay
    ref = lfilter(tf.b, tf.a, applied)
    np.testing.assert_allclose(run_driver(exe, f_slave), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
