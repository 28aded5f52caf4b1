"""The stable gains at 0 ms each way, from three searches, within 10 % (tests/teleoperation/search_independence.py)."""

import pytest

from tests.teleoperation.search_independence import assert_the_searches_agree


@pytest.mark.slow
def test_every_compensators_stable_gain_at_0_ms_is_the_same_whichever_the_search():
    assert_the_searches_agree(0)
