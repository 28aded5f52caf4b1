"""Excitation for N axes: segments one axis at a time, Hadamard signs that separate the columns of G."""

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from sysid.errors import ParameterError
from sysid.identification.excitation import (
    MultisineDesign,
    SweepDesign,
    multisine,
    swept_sine,
)
from sysid.io.excitation_file import read_excitation
from sysid.multiaxis.excitation import for_axes, hadamard_matrix


@pytest.mark.parametrize("order", [1, 2, 4, 8])
def test_hadamard_rows_are_orthogonal(order):
    h = hadamard_matrix(order)
    np.testing.assert_array_equal(h.T @ h, order * np.eye(order))  # exact: entries are +-1
    assert set(np.unique(h)) <= {-1.0, 1.0}


def test_hadamard_needs_a_power_of_two():
    with pytest.raises(ParameterError, match="power of two"):
        hadamard_matrix(3)


def test_sweep_segments_excite_one_axis_at_a_time():
    one = swept_sine(SweepDesign(duration_s=0.5, tail_s=0.2))
    exc = for_axes(one, 3)
    n = one.force_n.size
    assert exc.force_n.shape == (3 * n, 3) and exc.attrs["axis_layout"] == "segments"
    for j in range(3):
        seg = exc.force_n[j * n:(j + 1) * n]
        np.testing.assert_array_equal(seg[:, j], one.force_n)
        assert not np.any(np.delete(seg, j, axis=1))  # the other axes at exactly zero force


def test_hadamard_multisine_separates_every_bin():
    """Over the segments, sum_b U_b U_b^H = N_h |U|^2 I at every excited bin (exact up to rounding)."""
    ms = multisine(MultisineDesign(f_lo_hz=5.0, f_hi_hz=200.0, duration_s=0.8, periods=4))
    exc = for_axes(ms, 3)
    P, n_seg = ms.attrs["period_samples"], exc.attrs["hadamard_order"]
    seg = exc.attrs["segment_samples"]
    assert n_seg == 4 and exc.force_n.shape == (4 * seg, 3)
    # the last period of every segment, its DFT on the excited bins
    U = np.stack([np.fft.rfft(exc.force_n[(b + 1) * seg - P:(b + 1) * seg], axis=0) for b in range(n_seg)])
    bins = ms.design.bins()
    suu = np.einsum("bki,bkj->kij", U[:, bins], U[:, bins].conj())
    power = np.abs(np.fft.rfft(ms.force_n[:P]))[bins] ** 2
    np.testing.assert_allclose(suu, n_seg * power[:, None, None] * np.eye(3), atol=1e-9 * power.max())


def test_cli_writes_an_n_axis_excitation(tmp_path):
    r = CliRunner().invoke(cli, ["excite", "-o", str(tmp_path / "s.h5"), "--axes", "2", "--duration", "0.5",
                                 "--csv", str(tmp_path / "s.csv")])
    assert r.exit_code == 0, r.output
    assert "on 2 axes one at a time" in r.output and "(+1 s tail)" in r.output
    for name in ("s.h5", "s.csv"):
        exc = read_excitation(tmp_path / name)
        assert exc.force_n.shape == (2 * 7500, 2)  # (0.5 s + the default 1 s to settle) x 5 kHz per axis
