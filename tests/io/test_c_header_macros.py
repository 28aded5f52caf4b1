"""The C header's macros and comments are C: the delay is an integer literal where it is whole samples
(a double only for a fractional one), and the provenance comment writes JSON's true and null, never a
Python literal."""

import re

import pytest

from sysid.cancellation.filter_design import model_filter
from sysid.io.c_header import c_header, delay_macro
from sysid.io.model_file import model_dict, model_from_dict
from sysid.models import ReducedModel
from tests.conftest import chain_of


@pytest.mark.parametrize("delay_s, macro", [(0.0, "0"), (1.2e-3, "6"), (1.1e-3, "5.5")])
def test_the_delay_macro_is_an_integer_for_whole_samples(delay_s, macro):
    """At 5 kHz: none, 1.2 ms (6 samples, 6.000000000000001 in floating point) and 1.1 ms (5.5)."""
    chain = chain_of(delay_s=delay_s, drive_pole_hz=400.0)
    mf = model_from_dict(model_dict(None, ReducedModel(0.2, 5.0, 4e4), sample_rate_hz=5000.0, reduced_chain=chain))
    text = c_header(model_filter(mf, 5000.0), prefix="axis", provenance={"include_delay": True, "prewarp_hz": None})
    (line,) = [ln for ln in text.splitlines() if ln.startswith("#define AXIS_DELAY_SAMPLES")]
    assert line == f"#define AXIS_DELAY_SAMPLES {macro}"
    assert " * include_delay: true" in text and " * prewarp_hz: null" in text
    assert not re.search(r"\b(True|False|None)\b", text)


def test_delay_macro_rounding():
    assert delay_macro(6.000000000000001) == "6" and delay_macro(0.0) == "0" and delay_macro(5.96) == "5.96"
