"""Reading a CSV log's table as it comes from a real logger: comments, delimiters, units in headers.

The rules (README.md, "File formats"): the delimiter is the header's (``;`` if it holds one, then a
decimal comma is read as a point; else a tab; else ``,``). Blank lines, lines starting with ``#``
and the rest of a line after ``#`` are comments; a header written as the last comment before the
data (``# time,force,position``, numpy.savetxt's style) is used when the first line that is not a
comment is numeric. A header cell is a name, matched in any case, with an optional unit suffix in
brackets or parentheses (``Force [N]``, ``time (s)``). Every problem raises
:class:`~sysid.errors.InputError` naming the file and, where one is at fault, the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sysid.errors import InputError
from sysid.io.hdf5 import first_line
from sysid.io.recording import FOREIGN_FORCE_UNITS, FOREIGN_POSITION_UNITS, MIN_SAMPLES

__all__ = ["TIME_UNITS", "Table", "column_key", "declared_units", "read_table"]

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "ns": 1e-9}  # to seconds


_UNIT_SUFFIX = re.compile(r"\s*[\[(]([^\[\]()]*)[\])]\s*$")


_FORCE_SPELLINGS = {"n": "N", "nm": "N m", "n m": "N m", "n*m": "N m", "n.m": "N m", "n·m": "N m", "v": "V",
                    "a": "A"}


_LENGTH_SPELLINGS = {"m": "m", "rad": "rad", "v": "V"}


_PER_TIME = {"position": ("",), "velocity": ("/s",), "acceleration": ("/s^2", "/s2", "/s²", "/s/s")}


def _split_unit(cell: str) -> tuple[str, str | None]:
    """``"Force [N]"`` -> ``("force", "N")``: the column's key (lower case) and its unit, if any."""
    text = cell.strip().strip('"').strip("'")
    m = _UNIT_SUFFIX.search(text)
    if m is None:
        return text.strip().lower(), None
    return text[: m.start()].strip().lower(), m.group(1).strip()


def column_key(name: str) -> str:
    """A column's name as matched: lower case, without its unit (``"Force [N]"`` -> ``"force"``)."""
    return _split_unit(name)[0]


@dataclass(frozen=True)
class Table:
    """A CSV's columns: their keys and header units, the values, and each row's line in the file."""

    keys: list[str]
    units: list[str | None]
    values: np.ndarray  # rows x columns
    lines: np.ndarray  # 1-based line number of each row

    def column(self, key: str) -> np.ndarray:
        return self.values[:, self.keys.index(key)]

    def unit(self, key: str) -> str | None:
        return self.units[self.keys.index(key)]


def read_table(path: Path) -> Table:
    """The numeric table of a CSV file (rules in the module docstring), checked row by row.

    Parameters
    ----------
    path : Path

    Returns
    -------
    Table
        Column keys and header units, the values as float64, each row's line in the file.

    Raises
    ------
    InputError
        Not UTF-8, no header, repeated names, no rows, a row with the wrong number of values
        (naming its line), a non-numeric value (naming its column and line), decimal commas
        mixed with decimal points.
    """
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({first_line(exc)})") from None
    lines = text.splitlines()
    header, delimiter, first = _find_header(path, lines)
    cells = [_split_unit(c) for c in header.split(delimiter)]
    keys = [k for k, _ in cells]
    if len(set(keys)) != len(keys):
        raise InputError(f"{path}: repeated column names in header {keys}")
    rows, numbers = [], []
    for i in range(first, len(lines)):
        line = lines[i].split("#", 1)[0] if "#" in lines[i] else lines[i]
        if line.strip():
            rows.append(line)
            numbers.append(i + 1)
    if not rows:
        raise InputError(f"{path}: no data rows below the header (at least {MIN_SAMPLES} needed)")
    for line, number in zip(rows, numbers):
        if line.count(delimiter) != len(keys) - 1:
            raise InputError(f"{path}: malformed CSV: line {number} has {line.count(delimiter) + 1} values but "
                             f"the header names {len(keys)} columns")
    if delimiter == ";":
        rows = _decimal_points(path, rows, numbers)
    try:
        values = np.loadtxt(rows, delimiter=delimiter, comments=None, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        m = re.search(r"at row (\d+), column (\d+)", str(exc))
        if m is None:
            raise InputError(f"{path}: malformed CSV ({first_line(exc)})") from None
        row, col = int(m.group(1)), int(m.group(2))
        raise InputError(f"{path}: non-numeric value in column {keys[col - 1]!r} at line {numbers[row]}") from None
    return Table(keys=keys, units=[u for _, u in cells], values=values, lines=np.asarray(numbers))


def _find_header(path: Path, lines: list[str]) -> tuple[str, str, int]:
    """The header line, its delimiter and the index of the first line below it."""
    last_comment = None
    for i, line in enumerate(lines):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            last_comment = stripped.lstrip("#").strip()
            continue
        delimiter = _delimiter(stripped)
        if last_comment and _is_numeric(stripped, delimiter):
            # numpy.savetxt(header=...) writes the column names as a comment.
            comment_delimiter = _delimiter(last_comment)
            if last_comment.count(comment_delimiter) == stripped.count(comment_delimiter):
                return last_comment, comment_delimiter, i
        return stripped.split("#", 1)[0], delimiter, i + 1
    raise InputError(f"{path}: empty file (a header row naming time, force and position is needed)")


def _delimiter(line: str) -> str:
    return ";" if ";" in line else "\t" if "\t" in line else ","


def _is_numeric(line: str, delimiter: str) -> bool:
    cells = line.split("#", 1)[0].split(delimiter)
    try:
        for c in cells:
            float(c.replace(",", ".") if delimiter == ";" else c)
    except ValueError:
        return False
    return True


def _decimal_points(path: Path, rows: list[str], numbers: list[int]) -> list[str]:
    """Semicolon-separated rows with decimal commas (a European spreadsheet's export), as points."""
    with_comma = next((i for i, r in enumerate(rows) if "," in r), None)
    if with_comma is None:
        return rows
    with_point = next((i for i, r in enumerate(rows) if "." in r), None)
    if with_point is not None:
        raise InputError(f"{path}: numbers with a decimal comma (line {numbers[with_comma]}) and with a decimal "
                         f"point (line {numbers[with_point]}); use one")
    return [r.replace(",", ".") for r in rows]


def declared_units(table: Table, in_key: str, out_key: str, kind: str, where: str) -> dict[str, str]:
    """The force and position units the header states for the force and output columns.

    Parameters
    ----------
    table : Table
    in_key, out_key : str
        The force and output columns.
    kind : {"position", "velocity", "acceleration"}
        What the output measures: its unit is a length unit, per s or per s^2.
    where : str
        The file, for messages.

    Returns
    -------
    dict
        ``"force"`` (N, N m, V or A) and ``"position"`` (m, rad or V), each only where the
        header states it.

    Raises
    ------
    InputError
        A unit teleid does not read (``mm``, ``lbf``, ``counts``): refused rather than ignored,
        since a position in mm fitted as metres gives a mass a thousand times off.
    """
    declared = {}
    unit = table.unit(in_key)
    if unit is not None:
        if unit.lower() not in _FORCE_SPELLINGS:
            raise InputError(f"{where}: column {in_key!r} is in {unit!r}; force units teleid reads: "
                             f"{', '.join(FOREIGN_FORCE_UNITS)} (convert the column)")
        declared["force"] = _FORCE_SPELLINGS[unit.lower()]
    unit = table.unit(out_key)
    if unit is not None:
        base = next((unit[: len(unit) - len(s)] for s in _PER_TIME[kind] if unit.endswith(s)), None)
        if base is None or base.lower() not in _LENGTH_SPELLINGS:
            readable = ", ".join(f"{u}{_PER_TIME[kind][0]}" for u in FOREIGN_POSITION_UNITS)
            raise InputError(f"{where}: column {out_key!r} is in {unit!r}; {kind} units teleid reads: "
                             f"{readable} (convert the column)")
        declared["position"] = _LENGTH_SPELLINGS[base.lower()]
    return declared
