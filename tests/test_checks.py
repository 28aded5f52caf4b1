"""sysid.checks: one rule and one message per kind of value, raised as the caller asks."""

import numpy as np
import pytest

from sysid.checks import (
    MAX_RATE_HZ,
    check_band,
    check_choice,
    check_number,
    check_output_kind,
    check_positive,
    check_prewarp,
    check_rate,
)
from sysid.errors import InputError, ParameterError


@pytest.mark.parametrize("value, message", [
    (True, "x = True is not a number"),
    ("3", "x = '3' is not a number"),
    (None, "x = None is not a number"),
    (float("nan"), "x = nan is not finite"),
    (float("-inf"), "x = -inf is not finite"),
])
def test_check_number_names_the_value(value, message):
    with pytest.raises(ParameterError) as exc:
        check_number(value, "x")
    assert str(exc.value) == message


def test_check_number_accepts_numpy_and_python_numbers():
    assert check_number(np.float32(0.5), "x") == 0.5
    assert check_number(np.int64(3), "x") == 3.0 and isinstance(check_number(3, "x"), float)


@pytest.mark.parametrize("value, message", [(0, "m = 0 must be positive"), (-1.5, "m = -1.5 must be positive")])
def test_check_positive(value, message):
    with pytest.raises(ParameterError, match=f"^{message}$"):
        check_positive(value, "m")
    assert check_positive(2, "m") == 2.0


def test_check_rate_refuses_zero_and_above_the_limit():
    with pytest.raises(ParameterError, match=r"^fs_hz = 0\.0 must be positive$"):
        check_rate(0.0)
    with pytest.raises(ParameterError, match=r"^fs_hz = 2000000\.0 exceeds 1e\+06 Hz$"):
        check_rate(2 * MAX_RATE_HZ)
    assert check_rate(MAX_RATE_HZ) == MAX_RATE_HZ


@pytest.mark.parametrize("band, message", [
    ((0.0, 10.0), "band_hz = (0, 10) Hz: the lower edge must be positive"),
    ((-5.0, 10.0), "band_hz = (-5, 10) Hz: the lower edge must be positive"),
    ((80.0, 40.0), "band_hz = (80, 40) Hz is empty: the upper edge must exceed the lower"),
    ((50.0, 50.0), "band_hz = (50, 50) Hz is empty: the upper edge must exceed the lower"),
    ((100.0, 2500.1), "band_hz = (100, 2500.1) Hz: the upper edge is above Nyquist (2500 Hz)"),
    ((1.0, float("nan")), "band_hz[1] = nan is not finite"),
    ((1.0,), "band_hz = (1.0,) must be a pair (lo, hi) in Hz"),
    (7.0, "band_hz = 7.0 must be a pair (lo, hi) in Hz"),
])
def test_check_band_is_the_one_rule(band, message):
    with pytest.raises(ParameterError) as exc:
        check_band(band, 5000.0)
    assert str(exc.value) == message


def test_check_band_accepts_nyquist_and_arrays():
    assert check_band((0.1, 2500.0), 5000.0) == (0.1, 2500.0)
    assert check_band(np.array([58.0, 207.0]), 5000.0) == (58.0, 207.0)


def test_check_prewarp():
    assert check_prewarp(None, 5000.0) is None
    assert check_prewarp(72, 5000.0) == 72.0
    with pytest.raises(ParameterError, match=r"^prewarp_hz = 2500\.0 must be below Nyquist \(2500 Hz at 5000 Hz\)$"):
        check_prewarp(2500.0, 5000.0)
    with pytest.raises(ParameterError, match=r"^prewarp_hz = 0 must be positive$"):
        check_prewarp(0, 5000.0)


def test_output_kind_has_one_error_class_for_an_option():
    assert check_output_kind("velocity") == "velocity"
    with pytest.raises(ParameterError, match="^output_kind = 'force' is not one of position, velocity, acceleration$"):
        check_output_kind("force")


def test_a_reader_gets_its_error_class_and_file_name():
    # A file's content is bad input, not a bad option: the readers say so with InputError.
    with pytest.raises(InputError, match=r"^log\.h5: output_kind = 'x' is not one of"):
        check_output_kind("x", "log.h5: output_kind", error=InputError)
    with pytest.raises(InputError, match=r"^m\.json: reduced\.band_hz = \(200, 40\) Hz is empty"):
        check_band([200, 40], 5000.0, "m.json: reduced.band_hz", error=InputError)
    with pytest.raises(InputError, match=r"^f\.json: method = 'zoh' is not one of tustin$"):
        check_choice("zoh", ("tustin",), "f.json: method", error=InputError)


def test_the_readers_and_the_library_share_the_messages(tmp_path):
    # The same bad output kind gives the same class and message from read_log, read_mat and etfe.
    from sysid.identification.etfe import etfe
    from sysid.io.logs import read_log
    from sysid.io.matlab import read_mat

    expected = "output_kind = 'force' is not one of position, velocity, acceleration"
    for call in (lambda: read_log(tmp_path / "x.csv", output_kind="force"),
                 lambda: read_mat(tmp_path / "x.mat", output_kind="force"),
                 lambda: etfe(np.ones((1, 64)), np.ones((1, 64)), 1000.0, output_kind="force")):
        with pytest.raises(ParameterError) as exc:
            call()
        assert str(exc.value) == expected
