"""TESTBED.json, the simulated testbed's parameter file: its reader, its writer, and loop files.

The schema (sections ``master``, ``user``, ``slave``, ``environment``, ``loop``, optionally
``drive`` and ``sensor``) is :mod:`sysid.testbed`'s, which also validates it. Wherever a command
takes a testbed, it takes either a file or the name of a bundled testbed
(:data:`sysid.testbed.BUNDLED_TESTBEDS`: ``default``, ``backlash``, ``realistic``), so an installed
teleid can name its own testbeds from any directory; an existing file of that name wins.

A *loop file* (``teleid fit --loop``, ``teleid verify --loop``, ``teleid testbed --loop``) describes
only the contact loop: ``slave``, ``environment`` and ``loop`` are required (of their keys,
``slave.force_sensor_noise`` and ``environment.position`` default to 0); ``user`` is optional
(its ``mass`` sets the hand masses of ``fit --loop``'s grip set; default the bundled testbed's);
``master``, ``drive`` and ``sensor`` describe a master, which the fitted model replaces, and are
ignored with a note.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from sysid.coupled_testbed import BUNDLED_COUPLED_TESTBEDS
from sysid.errors import InputError
from sysid.testbed import (
    BUNDLED_TESTBEDS,
    DEFAULT_TESTBED,
    Testbed,
    bundled_testbed,
    testbed_from_dict,
)

__all__ = ["LOOP_SECTIONS", "MAX_TESTBED_BYTES", "LoopFile", "load_loop", "load_testbed", "testbed_source",
           "write_testbed"]

MAX_TESTBED_BYTES = 1 << 20  # a testbed file is under 2 kB; refuse to parse anything huge

LOOP_SECTIONS = ("slave", "environment", "loop")

_MASTER_SECTIONS = ("master", "drive", "sensor")

# What a loop file need not state: the simulator's force-sensor noise and the wall's position.
_LOOP_DEFAULTS = {"slave": {"force_sensor_noise": 0.0}, "environment": {"position": 0.0}}


def testbed_source(value: Path | str) -> Path | str:
    """An existing file as a :class:`~pathlib.Path`, else a bundled testbed's name as a str.

    Raises
    ------
    InputError
        Neither a file nor a bundled name; the message lists the names.
    """
    path = Path(value)
    if path.is_file():
        return path
    if str(value) in BUNDLED_TESTBEDS:
        return str(value)
    if str(value) in BUNDLED_COUPLED_TESTBEDS:
        n = BUNDLED_COUPLED_TESTBEDS[str(value)].n_axes
        raise InputError(f"{value!r} is a bundled {n}-axis testbed; this takes a one-axis testbed or loop "
                         f"({', '.join(BUNDLED_TESTBEDS)}, or a file)")
    raise InputError(f"{value}: no such file, and not a bundled testbed ({', '.join(BUNDLED_TESTBEDS)})")


def load_testbed(source: Path | str | None) -> Testbed:
    """A testbed: ``None`` gives the bundled default, a bundled name that testbed, else the file read.

    Examples
    --------
    >>> from sysid.io.testbed_file import load_testbed
    >>> load_testbed("backlash").master.backlash
    1e-05
    """
    if source is None:
        return DEFAULT_TESTBED
    where = testbed_source(source)
    if isinstance(where, str):
        return bundled_testbed(where)
    from sysid.io.atomic import read_json

    d = read_json(where, what="testbed", max_bytes=MAX_TESTBED_BYTES)
    return testbed_from_dict(d, source=str(where))


@dataclass(frozen=True)
class LoopFile:
    """A loop file read by :func:`load_loop`.

    Attributes
    ----------
    testbed : Testbed
        The file's ``slave``, ``environment``, ``loop`` (and ``user`` when given) around the
        bundled master, a placeholder: a loop's users (the loop tuning, verify's stability, the
        testbed of a fitted device) take the master from the fitted model.
    notes : tuple of str
        What was ignored, for the command to print.
    source : str
        The file or the bundled name.
    """

    testbed: Testbed
    notes: tuple[str, ...]
    source: str


def load_loop(source: Path | str) -> LoopFile:
    """Read a loop file (module docstring), or take a bundled testbed's loop by name.

    Raises
    ------
    InputError
        A missing loop section or an invalid value, naming the file and the key.

    Examples
    --------
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> from sysid.io.testbed_file import load_loop
    >>> from sysid.testbed import DEFAULT_TESTBED
    >>> d = DEFAULT_TESTBED.to_dict()
    >>> path = Path(tempfile.mkdtemp()) / "loop.json"
    >>> _ = path.write_text(json.dumps({k: d[k] for k in ("slave", "environment", "loop")}))
    >>> loop = load_loop(path)
    >>> loop.testbed.loop.rate_hz, loop.notes
    (5000.0, ())
    """
    where = testbed_source(source)
    if isinstance(where, str):
        # a bundled testbed's drive and sensor belong to its master, which the fitted model replaces
        return LoopFile(replace(bundled_testbed(where), drive=None, sensor=None), (), where)
    from sysid.io.atomic import read_json

    d = read_json(where, what="loop", max_bytes=MAX_TESTBED_BYTES)
    if not isinstance(d, dict):
        raise InputError(f"{where}: expected a JSON object at the top level")
    for section in LOOP_SECTIONS:
        if not isinstance(d.get(section), dict):
            raise InputError(f"{where}: missing section {section!r} (a loop file needs {', '.join(LOOP_SECTIONS)})")
    ignored = [s for s in _MASTER_SECTIONS if d.get(s) is not None]
    notes: tuple[str, ...] = ()
    if ignored:
        notes = (f"{where}: section(s) {', '.join(repr(s) for s in ignored)} ignored: the master is the fitted "
                 "model's",)
    placeholder = DEFAULT_TESTBED.to_dict()
    full = {key: value for key, value in d.items() if key not in _MASTER_SECTIONS}
    for section, defaults in _LOOP_DEFAULTS.items():
        full[section] = {**defaults, **full[section]}
    full["master"] = placeholder["master"]
    full.setdefault("user", placeholder["user"])
    return LoopFile(testbed_from_dict(full, source=str(where)), notes, str(where))


def write_testbed(path, testbed: Testbed, *, extra: dict | None = None, force: bool = False) -> dict:
    """Write ``testbed`` as TESTBED.json atomically (``extra`` adds top-level keys, e.g. where it came
    from), with its ``units`` (:data:`sysid.testbed.TESTBED_UNITS`); return the object written.
    :func:`load_testbed` reads it back to the same testbed."""
    from sysid.io.atomic import write_json_atomic
    from sysid.testbed import TESTBED_UNITS

    d = {**testbed.to_dict(), "units": dict(TESTBED_UNITS)}
    d.update(extra or {})
    write_json_atomic(path, d, force=force)
    return d


