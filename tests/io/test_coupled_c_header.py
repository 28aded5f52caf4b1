"""The N-axis C header: compiles cleanly, reproduces the JSON's state-space simulation (scipy's dlsim) to
1e-9 in double, the single-precision recursion bit for bit in float."""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import dlsim

from sysid.cancellation.coupled_filter import default_coupled_filter
from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
from sysid.io.coupled_c_header import coupled_c_header
from sysid.io.coupled_filter_file import load_coupled_filter, write_coupled_filter
from sysid.state_space import lsim_float32, ss_float32_deviation

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2"]

DRIVER = r"""
#include <stdio.h>
#include "cancel3.h"

int main(void)
{
    cancel3_t f;
    T u[3], y[3];
    double a, b, c;
    cancel3_init(&f);
    while (scanf("%lf %lf %lf", &a, &b, &c) == 3) {
        u[0] = (T)a; u[1] = (T)b; u[2] = (T)c;
        cancel3_step(&f, u, y);
        printf("%.17g %.17g %.17g\n", (double)y[0], (double)y[1], (double)y[2]);
    }
    return 0;
}
"""


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """FILTER.json of the 3-axis testbed's coupled filter with a chain on two axes (a fractional latency
    and a drive pole, a whole-sample latency), as export writes it, and the filter read back."""
    from dataclasses import replace

    tb = replace(BUNDLED_COUPLED_TESTBEDS["3-axis-strong"], drive_pole_hz=(400.0, None, None),
                 latency_s=(0.00123, 0.0, 0.0004))
    filt, _ = default_coupled_filter(tb)
    path = tmp_path_factory.mktemp("coupled") / "filter.json"
    write_coupled_filter(path, filt)
    return load_coupled_filter(path)


def run(tmp_path: Path, header: str, c_type: str, u: np.ndarray) -> np.ndarray:
    (tmp_path / "cancel3.h").write_text(header)
    (tmp_path / "driver.c").write_text(DRIVER.replace("T u", f"{c_type} u").replace("(T)", f"({c_type})"))
    exe = tmp_path / "driver"
    proc = subprocess.run([CC, *STRICT, "-o", str(exe), str(tmp_path / "driver.c")], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    text = "\n".join(" ".join(repr(float(v)) for v in row) for row in u) + "\n"
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return np.array([[float(v) for v in line.split()] for line in out.stdout.splitlines()])


@needs_cc
def test_double_header_reproduces_dlsim_of_the_json(tmp_path, exported, rng):
    u = 2.0 * rng.standard_normal((4000, 3))
    s = exported.system
    _, ref, _ = dlsim((s.A, s.B, s.C, s.D, 1 / s.sample_rate_hz), u)
    got = run(tmp_path, coupled_c_header(exported, prefix="cancel3"), "double", u)
    assert got.shape == ref.shape
    # Required by the header's contract: 1e-9 of the largest output. The literals round-trip every double
    # and the sums differ from dlsim's matrix products only in their order (and the zeros left out).
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


@needs_cc
def test_float_header_is_the_single_precision_recursion(tmp_path, exported):
    # the input ss_float32_deviation measures the printed figure on (its seed 0, 1 N rms)
    u = np.random.default_rng(0).standard_normal((1500, 3)).astype(np.float32).astype(float)
    deviation = ss_float32_deviation(exported.system, n_samples=1500)
    header = coupled_c_header(exported, prefix="cancel3", c_type="float", float_deviation=deviation)
    got = run(tmp_path, header, "float", u)
    # C with FLT_EVAL_METHOD 0 and no contraction (-std=c99) computes every sum as lsim_float32 does
    np.testing.assert_array_equal(got, lsim_float32(exported.system, u).astype(float))
    printed = float(re.search(r"Worst deviation from the double filter: (\S+)", header).group(1))
    worst = np.max(np.abs(got - exported.lsim(u)))
    assert worst <= printed  # the same input sequence, the figure rounded up


def test_header_has_no_includes_and_no_allocation(exported):
    code = coupled_c_header(exported, prefix="axis3")
    assert "#include" not in code.split("*/", 1)[1] and "malloc" not in code
    assert "void axis3_step(axis3_t *f, const double force[3], double x_hat[3])" in code
    assert "#define AXIS3_N_AXES 3" in code and "#ifndef AXIS3_H" in code
