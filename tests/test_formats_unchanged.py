"""Every file format is unchanged by refactoring: MODEL.json, FILTER.json, the C header, verify's
and run-controller's JSON, written on the fixtures, against the snapshots in tests/golden/.

Keys, types, strings and the header's text must match exactly. Numbers must match to what
rounding alone can move them: a refactor may reorder floating-point operations (one Tustin map
instead of three, say), and another CPU rounds differently (numpy's SIMD sin, OpenBLAS's kernels:
the paper's sweep differs in its last bit on 107 of 15,000 samples between an AVX2 and an AVX-512
machine). Through an optimiser stopped at a relative cost step of 1e-10 that moves a fitted
parameter by up to 1e-6 of itself, far less than its 1e-3-1e-4 uncertainty (REL, 1e-5); the
structure search's scores, from fits stopped at 1e-5, by up to 1e-5 (SEARCH_REL); a contact
simulation that loses contact is a nonlinear, sensitive system, and its oscillation figures move by
a few per cent (NONLINEAR_REL). A result must not change beyond these. A deliberate change of results
regenerates the snapshots (``python -m tests.golden.outputs``) in the same commit, which says why.
"""

import json
import math
import re

import pytest

from tests.golden.outputs import FILES, GOLDEN, normalised, run_all

REL = 1e-5


SEARCH_REL = 1e-4  # the search's held-out scores ($.*.tried.*): its fits stop at a relative cost step of 1e-5


NONLINEAR_REL = 0.1  # an unstable contact run's figures ($.failure.*) and the transparency of runs that bounce


def _tolerance(where: str) -> float:
    if ".tried." in where:
        return SEARCH_REL
    if where.startswith(("$.failure.", "$.transparency")):
        return NONLINEAR_REL
    return REL


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("formats")
    run_all(out)
    return out


def _compare(a, b, where="$"):
    assert type(a) is type(b) or (isinstance(a, (int, float)) and isinstance(b, (int, float))
                                  and not isinstance(a, bool) and not isinstance(b, bool)), \
        f"{where}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, dict):
        assert sorted(a) == sorted(b), f"{where}: keys differ: {sorted(set(a) ^ set(b))}"
        for k in a:
            _compare(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), f"{where}: {len(a)} items != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            _compare(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert math.isclose(a, b, rel_tol=_tolerance(where), abs_tol=1e-300), f"{where}: {a!r} != {b!r}"
    elif isinstance(a, str) and isinstance(b, str) and re.search(r"\d\.\d", a):
        _compare_numbers_in_text(a, b, where)
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


_NUMBER = re.compile(r"[-+]?\d+\.\d*(?:[eE][-+]?\d+)?|[-+]?\d+(?:[eE][-+]?\d+)")


def _compare_numbers_in_text(a: str, b: str, where: str):
    """Text with numbers in it (a header line, a message): equal words, numbers within REL."""
    assert _NUMBER.sub("#", a) == _NUMBER.sub("#", b), f"{where}: {a!r} != {b!r}"
    for x, y in zip(_NUMBER.findall(a), _NUMBER.findall(b)):
        assert math.isclose(float(x), float(y), rel_tol=max(REL, 10 ** -(len(x.split('e')[0]) - 3))), \
            f"{where}: {x} != {y} in {a!r}"


@pytest.mark.parametrize("name", FILES)
def test_format_matches_the_snapshot(written, name):
    golden = json.loads((GOLDEN / (name + ".golden.json")).read_text())
    _compare(normalised(written, name), golden)
