"""Shared fixtures: a seeded rng, paths to the bundled data and to the shared real data."""

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
REALDATA = ROOT.parent / "shared" / "realdata"


@pytest.fixture
def rng():
    """A fresh, seeded generator per test (never global state)."""
    return np.random.default_rng(20261213)


@pytest.fixture
def data_dir() -> Path:
    return DATA


@pytest.fixture
def realdata() -> Path:
    """``../shared/realdata`` beside the project; tests using it skip where a clone lacks it."""
    if not REALDATA.is_dir():
        pytest.skip(f"real data folder {REALDATA} is absent (it is not part of the repository)")
    return REALDATA
