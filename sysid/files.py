"""Writing outputs safely: refuse to overwrite unless asked, write atomically, never write NaN.

A crash, a kill or an exception midway through writing must leave the previous file intact and no
stray temporary file: every writer here writes to a temporary file in the target's directory and
renames it into place with :func:`os.replace`, which is atomic on POSIX and Windows.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError, OutputExistsError

TMP_PREFIX = ".teleid-tmp-"


def check_outputs(paths: Iterable[Path | str | None], *, force: bool) -> None:
    """Refuse, before any work is done, outputs that exist (unless ``force``) or repeat each other."""
    seen: set[Path] = set()
    for p in paths:
        if p is None:
            continue
        path = Path(p)
        resolved = path.resolve()
        if resolved in seen:
            raise OutputExistsError(f"{path}: the same output file is named twice")
        seen.add(resolved)
        if path.exists() and not force:
            raise OutputExistsError(f"{path}: output exists; use --force to overwrite it")
        if path.exists() and path.is_dir():
            raise OutputExistsError(f"{path}: output is a directory")
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise InputError(f"{path}: output directory {parent} does not exist")


@contextmanager
def atomic_path(path: Path | str, *, force: bool = False):
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    The temporary file is removed if the block raises (including KeyboardInterrupt), so the old file
    stays intact and nothing is left behind.
    """
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: output exists; use --force to overwrite it")
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp_name = tempfile.mkstemp(prefix=TMP_PREFIX, suffix=path.suffix, dir=directory)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        # mkstemp creates 0600; give the file the mode a plain open() would (or the old file's).
        mode = path.stat().st_mode & 0o777 if path.exists() else 0o666 & ~_umask()
        os.chmod(tmp, mode)
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: Path | str, data: bytes, *, force: bool = False) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path, force=force) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())


def write_text_atomic(path: Path | str, text: str, *, force: bool = False) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"), force=force)


def _check_finite(obj, where: str = "$") -> None:
    if isinstance(obj, float) and not math.isfinite(obj):
        raise ValueError(f"refusing to write a non-finite number at {where}")
    if isinstance(obj, dict):
        for k, v in obj.items():
            _check_finite(v, f"{where}.{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _check_finite(v, f"{where}[{i}]")


def write_json_atomic(path: Path | str, obj, *, force: bool = False) -> None:
    """Write ``obj`` as indented JSON atomically; NaN and infinity are refused, never written."""
    _check_finite(obj)
    text = json.dumps(obj, indent=2, allow_nan=False) + "\n"
    write_text_atomic(path, text, force=force)


def write_with(path: Path | str, writer: Callable[[Path], None], *, force: bool = False) -> None:
    """Call ``writer(tmp_path)`` to produce the file, then rename it onto ``path``."""
    with atomic_path(path, force=force) as tmp:
        writer(tmp)
