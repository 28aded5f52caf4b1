"""Reading small JSON inputs and writing outputs safely: refuse to overwrite unless asked, never half
a file, never NaN.

Every output is written to a temporary file beside its target (the same directory, so the same
file system) and renamed onto it with :func:`os.replace`, which POSIX makes atomic: whoever opens the
target, even after a crash or a kill midway, finds the old file or the new one, never part of one.
An exception (Ctrl-C included) removes the temporary file; a SIGKILL or a power cut can leave it
behind, under a name starting with :data:`TMP_PREFIX`, never under the target's name.

A command's outputs land together (:func:`all_or_nothing`, around every ``teleid`` command): inside
the block each finished temporary file waits, and all are renamed when the block ends without an
exception; an exception or Ctrl-C removes them all, so a command that fails leaves none of its
outputs and its re-run is not refused.
"""

from __future__ import annotations

import contextvars
import json
import math
import os
import secrets
import signal
import stat
import threading
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from pathlib import Path

from sysid.errors import InputError, NumericalError, OutputExistsError

__all__ = [
    "TMP_PREFIX",
    "Landing",
    "all_or_nothing",
    "check_outputs",
    "json_safe",
    "read_json",
    "write_json_atomic",
    "write_text_atomic",
    "write_with",
]

TMP_PREFIX = ".teleid-tmp-"

# The renames waiting for the end of the all_or_nothing block around the command, (temporary, target).
_PENDING: contextvars.ContextVar[list[tuple[Path, Path]] | None] = contextvars.ContextVar(
    "teleid_pending_outputs", default=None)


def read_json(path: Path | str, *, what: str, max_bytes: int):
    """Parse a small JSON input file defensively; every problem is one InputError naming the file.

    ``what`` names the expected content in messages ("model", "filter", "testbed"); files larger than
    ``max_bytes`` are refused before they are read.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise InputError(f"{path}: is a directory, not a {what} file")
        size = path.stat().st_size
        if size > max_bytes:
            raise InputError(f"{path}: {size} bytes is too large for a {what} file (limit {max_bytes})")
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read {what} file ({exc.strerror or exc})") from None
    if not data.strip():
        raise InputError(f"{path}: empty file (expected a {what} JSON object)")
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file (expected a {what} JSON object)") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise InputError(f"{path}: not valid JSON (nested too deeply)") from None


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
        if not path.parent.is_dir():
            raise InputError(f"{path}: output directory {path.parent} does not exist")


class Landing:
    """What :func:`all_or_nothing` yields: whether the block's outputs have landed.

    Attributes
    ----------
    landed : bool
        Every output of the block was renamed into place (also True for a block that wrote none
        and ended without an exception).
    sigint_handler
        With ``hold_sigint``: the SIGINT handler to restore (:meth:`release`) once the caller is
        done; None otherwise, or before the outputs landed.
    """

    def __init__(self) -> None:
        self.landed = False
        self.sigint_handler = None

    def release(self) -> None:
        """Restore the SIGINT handler a ``hold_sigint`` block left ignored (nothing otherwise)."""
        previous, self.sigint_handler = self.sigint_handler, None
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


@contextmanager
def all_or_nothing(*, hold_sigint: bool = False):
    """Outputs written inside the block land together when it ends without an exception, and none of
    them when it raises (KeyboardInterrupt included). A nested block joins the outer one.

    While the finished outputs are renamed into place SIGINT is ignored (in the main thread), so
    an interrupt cannot leave some of them in place. With ``hold_sigint`` it stays ignored after
    they landed, until the caller calls :meth:`Landing.release` on the yielded object: ``teleid``
    does so as it exits, so that a Ctrl-C after its outputs landed cannot turn a finished command
    into an interrupted one.

    Yields
    ------
    Landing
        Its ``landed`` says, after the block, whether the outputs are in place.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from sysid.io.atomic import all_or_nothing, write_text_atomic
    >>> d = Path(tempfile.mkdtemp())
    >>> try:
    ...     with all_or_nothing():
    ...         write_text_atomic(d / "a.txt", "first")
    ...         raise KeyboardInterrupt
    ... except KeyboardInterrupt:
    ...     pass
    >>> list(d.iterdir())
    []
    """
    landing = Landing()
    if _PENDING.get() is not None:
        yield landing
        landing.landed = True
        return
    pending: list[tuple[Path, Path]] = []
    token = _PENDING.set(pending)
    try:
        yield landing
        # The renames run with SIGINT ignored; an interrupt before that point is handled by the
        # ``finally`` below, which removes every temporary file still waiting.
        with _sigint_ignored(hold=hold_sigint) as previous:
            for tmp, path in pending:
                os.replace(tmp, path)
            landing.landed = True
            landing.sigint_handler = previous if hold_sigint else None
    finally:
        _PENDING.reset(token)
        if not landing.landed:
            _remove(pending)


def write_with(path: Path | str, writer: Callable, *, force: bool = False) -> None:
    """Produce ``path`` by calling ``writer(fh)`` with a binary file open for writing and reading.

    ``fh`` is a temporary file beside ``path`` (``h5py.File(fh, "w")``, ``figure.savefig(fh)`` and
    ``fh.write(data)`` all work); once ``writer`` returns it is flushed to disk and renamed onto
    ``path`` (inside :func:`all_or_nothing`: when the block ends). If ``writer`` raises, it is removed.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``force`` is False.
    """
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: output exists; use --force to overwrite it")
    tmp = path.with_name(f"{TMP_PREFIX}{secrets.token_hex(8)}{path.suffix}")
    pending = _PENDING.get()
    entry = (tmp, path)
    if pending is not None:
        pending.append(entry)  # before the file exists: an interrupt from here on removes it
    try:
        _create_beside(tmp, path)
        with open(tmp, "w+b") as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())  # the data are on disk before a name points at them
        if pending is None:
            os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        if pending is not None and entry in pending:
            pending.remove(entry)
        raise


def _create_beside(tmp: Path, path: Path) -> None:
    """Create ``tmp`` empty, with the mode open() would give ``path`` (the old file's when it exists)."""
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    if path.exists():
        os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))


def _remove(pending: list[tuple[Path, Path]]) -> None:
    for tmp, _ in pending:
        tmp.unlink(missing_ok=True)


@contextmanager
def _sigint_ignored(*, hold: bool = False):
    """SIGINT ignored inside the block (main thread only); yields the previous handler. With
    ``hold`` it is not restored at the end: the caller restores it (:meth:`Landing.release`)."""
    if threading.current_thread() is not threading.main_thread():
        yield None
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    restore = True
    try:
        yield previous
        restore = not hold
    finally:
        if restore:
            signal.signal(signal.SIGINT, previous)


def write_text_atomic(path: Path | str, text: str, *, force: bool = False) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`write_with`)."""
    data = text.encode("utf-8")
    write_with(path, lambda fh: fh.write(data), force=force)


def _check_finite(obj, where: str = "$") -> None:
    if isinstance(obj, float) and not math.isfinite(obj):
        raise NumericalError(f"refusing to write a non-finite number at {where}")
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


def json_safe(d):
    """Turn numpy scalars into floats; NaN (e.g. unknown uncertainty) becomes None, never written."""
    if isinstance(d, dict):
        return {k: json_safe(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [json_safe(v) for v in d]
    if hasattr(d, "item") and not isinstance(d, (str, bytes)):
        d = d.item()
    if isinstance(d, float) and not math.isfinite(d):
        return None
    return d
