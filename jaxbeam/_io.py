"""Atomic output: every file is written to a temporary sibling and renamed, so none is ever left half-written."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def temporary_beside(path) -> str:
    """A new empty file beside ``path`` with its suffix (a hidden name), to be filled and then :func:`commit`-ted."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    return tmp


def commit(tmp, path) -> None:
    """Renames the finished temporary ``tmp`` onto ``path`` (atomic on one file system), with the permissions a new
    file gets under the umask (mkstemp creates it 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, path)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yields a temporary path beside ``path`` (same suffix); renames it onto ``path`` on success."""
    tmp = temporary_beside(path)
    try:
        yield tmp
        commit(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path, text: str) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)


def ensure_dir(path) -> Path:
    """Creates ``path`` if needed and checks it is writable; raises OSError with a clear message otherwise."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OSError(f"cannot create output directory {str(path)!r}: {err.strerror}") from None
    if not path.is_dir() or not os.access(path, os.W_OK):
        raise OSError(f"output directory {str(path)!r} is not a writable directory")
    return path
