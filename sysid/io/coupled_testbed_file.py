"""TESTBED.json of an N-axis testbed: its reader and writer, and which source names one.

The schema is :mod:`sysid.coupled_testbed`'s (``n_axes`` > 1), which also validates it. Wherever a
command takes an N-axis testbed it takes a file or the name of a bundled one
(:data:`sysid.coupled_testbed.BUNDLED_COUPLED_TESTBEDS`: ``3-axis``, ``3-axis-strong``); an
existing file of that name wins, as for the one-axis testbeds (:mod:`sysid.io.testbed_file`).
"""

from __future__ import annotations

from pathlib import Path

from sysid.coupled_testbed import (
    BUNDLED_COUPLED_TESTBEDS,
    CoupledTestbed,
    bundled_coupled_testbed,
    coupled_testbed_from_dict,
    is_coupled_dict,
)
from sysid.errors import InputError
from sysid.io.testbed_file import MAX_TESTBED_BYTES

__all__ = ["is_coupled_source", "load_coupled_testbed", "write_coupled_testbed"]


def is_coupled_source(source: Path | str | None) -> bool:
    """Whether ``source`` names an N-axis testbed: a file whose ``n_axes`` is not 1, or a bundled
    N-axis name that is not an existing file. None (the bundled default) is one-axis; an unreadable
    file is not N-axis (its reader says what is wrong with it)."""
    if source is None:
        return False
    path = Path(source)
    if path.is_file():
        from sysid.io.atomic import read_json

        try:
            return is_coupled_dict(read_json(path, what="testbed", max_bytes=MAX_TESTBED_BYTES))
        except InputError:
            return False
    return str(source) in BUNDLED_COUPLED_TESTBEDS


def load_coupled_testbed(source: Path | str) -> CoupledTestbed:
    """An N-axis testbed: a bundled name that testbed, else the file read and validated.

    Examples
    --------
    >>> from sysid.io.coupled_testbed_file import load_coupled_testbed
    >>> tb = load_coupled_testbed("3-axis")
    >>> tb.n_axes, [round(v, 3) for v in tb.environment.normal]
    (3, [0.758, 0.531, 0.379])
    """
    path = Path(source)
    if not path.is_file():
        if str(source) in BUNDLED_COUPLED_TESTBEDS:
            return bundled_coupled_testbed(str(source))
        raise InputError(f"{source}: no such file, and not a bundled N-axis testbed "
                         f"({', '.join(BUNDLED_COUPLED_TESTBEDS)})")
    from sysid.io.atomic import read_json

    d = read_json(path, what="testbed", max_bytes=MAX_TESTBED_BYTES)
    if not is_coupled_dict(d):
        raise InputError(f"{path}: is a one-axis testbed (no n_axes); an N-axis loop needs n_axes and the N-axis "
                         "sections (sysid/coupled_testbed.py)")
    return coupled_testbed_from_dict(d, source=str(path))


def write_coupled_testbed(path, testbed: CoupledTestbed, *, force: bool = False) -> dict:
    """Write ``testbed`` atomically; :func:`load_coupled_testbed` reads it back to the same testbed."""
    from sysid.io.atomic import write_json_atomic

    d = testbed.to_dict()
    write_json_atomic(path, d, force=force)
    return d
