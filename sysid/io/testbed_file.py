"""Reading a testbed JSON file (``data/testbed.json`` and the user's own)."""

from __future__ import annotations

from pathlib import Path

from sysid.testbed import (
    DEFAULT_TESTBED,
    Testbed,
    testbed_from_dict,
)

__all__ = ["MAX_TESTBED_BYTES", "load_testbed"]

MAX_TESTBED_BYTES = 1 << 20  # a testbed file is under 2 kB; refuse to parse anything huge


def load_testbed(path: Path | str | None) -> Testbed:
    """Read a testbed JSON file; ``None`` gives the bundled default."""
    if path is None:
        return DEFAULT_TESTBED
    from sysid.io.atomic import read_json

    d = read_json(path, what="testbed", max_bytes=MAX_TESTBED_BYTES)
    return testbed_from_dict(d, source=str(path))

