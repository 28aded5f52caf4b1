"""Reading small inputs and writing outputs safely: refuse to overwrite unless asked, write atomically, never write NaN.

A crash, a kill or an exception midway through writing must leave the previous file intact and no
stray temporary file. :func:`atomic_file` writes into an *unnamed* file in the target's directory
(Linux ``O_TMPFILE``): until it is complete it has no name, so even SIGKILL leaves nothing behind.
When complete it is linked in: directly as the target when there is none, otherwise under a
temporary name that :func:`os.replace` (atomic on POSIX) renames onto the target. Where unnamed
files are unavailable (another OS or file system, or no right to link them) it falls back to a
named temporary file, removed on any exception.

A command that writes several outputs (``teleid fit -o m.json --etfe-out e.h5 --plot f.png``) runs
inside :func:`all_or_nothing`: each output is written completely as above, but none is linked in
until the whole command has succeeded, and then all are; an exception or Ctrl-C (KeyboardInterrupt)
anywhere before that leaves none of them, so the re-run does not trip over half the outputs.
"""

from __future__ import annotations

import contextvars
import json
import math
import os
import signal
import tempfile
import threading
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from sysid.errors import InputError, NumericalError, OutputExistsError

__all__ = [
    "TMP_PREFIX",
    "all_or_nothing",
    "atomic_file",
    "atomic_path",
    "check_outputs",
    "json_safe",
    "read_json",
    "write_bytes_atomic",
    "write_json_atomic",
    "write_text_atomic",
    "write_with",
]

TMP_PREFIX = ".teleid-tmp-"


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
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise InputError(f"{path}: output directory {parent} does not exist")


_AT_FDCWD = -100


_AT_EMPTY_PATH = 0x1000


def _link_fd(fd: int, dest: Path) -> bool:
    """Give the unnamed file ``fd`` the name ``dest`` (which must not exist). False if impossible."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.linkat(fd, b"", _AT_FDCWD, os.fsencode(dest), _AT_EMPTY_PATH) == 0:
            return True
    except (OSError, AttributeError):
        pass
    try:  # unprivileged route where /proc allows it
        os.link(f"/proc/self/fd/{fd}", dest)
        return True
    except OSError:
        return False


@dataclass
class _Staged:
    """A finished output waiting to be linked in: an unnamed file's descriptor, or a named temporary."""

    path: Path
    fd: int | None = None
    tmp: Path | None = None

    def commit(self) -> None:
        if self.fd is not None:
            try:
                _install_fd(self.fd, self.path)
            finally:
                os.close(self.fd)
                self.fd = None
        elif self.tmp is not None:
            os.replace(self.tmp, self.path)
            self.tmp = None

    def discard(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        if self.tmp is not None:
            self.tmp.unlink(missing_ok=True)
            self.tmp = None


_STAGED: contextvars.ContextVar[list[_Staged] | None] = contextvars.ContextVar("teleid_staged_outputs", default=None)


@contextmanager
def all_or_nothing():
    """Outputs written by :func:`atomic_file` and :func:`atomic_path` inside the block land together
    when the block succeeds, and none of them when it raises (KeyboardInterrupt included).

    Nested blocks join the outermost one. While the finished outputs are linked in, SIGINT is
    ignored (in the main thread), so an interrupt cannot leave some of them in place.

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
    >>> (d / "a.txt").exists()
    False
    """
    if _STAGED.get() is not None:
        yield
        return
    staged: list[_Staged] = []
    token = _STAGED.set(staged)
    try:
        yield
    except BaseException:
        for s in staged:
            s.discard()
        raise
    else:
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            for s in staged:
                s.commit()
        except BaseException:
            for s in staged:
                s.discard()
            raise
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)
    finally:
        _STAGED.reset(token)


def _install_fd(fd: int, path: Path) -> None:
    """Give the finished unnamed file ``fd`` the name ``path`` (replacing what is there)."""
    directory = path.parent if str(path.parent) else Path(".")
    if path.exists():
        os.fchmod(fd, path.stat().st_mode & 0o777)
    if not path.exists() and _link_fd(fd, path):
        return
    tmp = directory / f"{TMP_PREFIX}{os.getpid()}-{fd:x}-{id(path):x}{path.suffix}"
    if _link_fd(fd, tmp):
        try:
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return
    # Linking is not allowed here: copy the finished content through a named temporary file.
    with os.fdopen(os.dup(fd), "rb") as src:
        src.seek(0)
        with _named_temporary(path) as named, open(named, "wb") as out:
            while chunk := src.read(1 << 20):
                out.write(chunk)
            out.flush()
            os.fsync(out.fileno())
        os.replace(named, path)


@contextmanager
def atomic_file(path: Path | str, *, force: bool = False):
    """Yield an open, seekable binary file; it replaces ``path`` only if the block succeeds (and,
    inside :func:`all_or_nothing`, only once the whole group has).

    ``h5py.File(fh, "w")``, ``figure.savefig(fh, format="png")`` and ``fh.write(bytes)`` all work.
    """
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: output exists; use --force to overwrite it")
    directory = path.parent if str(path.parent) else Path(".")
    try:
        fd = os.open(directory, os.O_TMPFILE | os.O_RDWR, 0o666)
    except (AttributeError, OSError):
        with atomic_path(path, force=force) as tmp, open(tmp, "w+b") as fh:
            yield fh
        return
    with os.fdopen(fd, "w+b") as fh:
        yield fh
        fh.flush()
        os.fsync(fh.fileno())
        staged = _STAGED.get()
        if staged is not None:
            staged.append(_Staged(path, fd=os.dup(fh.fileno())))
        else:
            _install_fd(fh.fileno(), path)


@contextmanager
def _named_temporary(path: Path):
    """A named temporary file beside ``path``, with the mode a plain open() would give (or the old
    file's); removed if the block raises."""
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp_name = tempfile.mkstemp(prefix=TMP_PREFIX, suffix=path.suffix, dir=directory)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        # mkstemp creates 0600; give the file the mode a plain open() would (or the old file's).
        mode = path.stat().st_mode & 0o777 if path.exists() else 0o666 & ~_umask()
        os.chmod(tmp, mode)
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_path(path: Path | str, *, force: bool = False):
    """Yield a named temporary path beside ``path``; rename it onto ``path`` if the block succeeds
    (inside :func:`all_or_nothing`: when the whole group has).

    For writers that need a file name. The temporary file is removed if the block raises (including
    KeyboardInterrupt); unlike :func:`atomic_file`, a SIGKILL midway leaves it behind.
    """
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: output exists; use --force to overwrite it")
    with _named_temporary(path) as tmp:
        yield tmp
        staged = _STAGED.get()
        if staged is not None:
            staged.append(_Staged(path, tmp=tmp))
        else:
            os.replace(tmp, path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: Path | str, data: bytes, *, force: bool = False) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_file(path, force=force) as fh:
        fh.write(data)


def write_text_atomic(path: Path | str, text: str, *, force: bool = False) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"), force=force)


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


def write_with(path: Path | str, writer: Callable, *, force: bool = False) -> None:
    """Call ``writer(fh)`` with an open binary file (see :func:`atomic_file`) to produce ``path``.

    ``h5py.File(fh, "w")`` accepts the file object as it would a name.
    """
    with atomic_file(path, force=force) as fh:
        writer(fh)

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
