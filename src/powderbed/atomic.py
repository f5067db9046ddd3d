"""Atomic file writes: a reader (or a resumed run) sees the old file or the new one, never half of one.

Every file powderbed writes goes through :func:`atomic_path`: the content is written to a
temporary file next to the target (``.NAME.PID.tmp``, same file system) and moved onto it with
``os.replace``.  If writing fails the temporary file is removed and the target is untouched,
so a checkpoint that fails on a full disk leaves the previous checkpoint in place.  A full
disk (or quota) is reported as :class:`DiskFullError`, one message naming the path.

A process killed while writing leaves its temporary file behind; :func:`remove_stale_temporaries`
removes those of a directory (``simulate --resume`` does so before continuing).
"""

from __future__ import annotations

import errno
import json
import os
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

#: names of the temporary files of :func:`atomic_path`, including those pyevtk derives from them
_TEMPORARY = re.compile(r"^\..+\.\d+\.(tmp|vtu|pvd)$")
_NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


class DiskFullError(OSError):
    """A write failed because the file system is full (or the quota used up); names the path."""

    def __init__(self, path: str | os.PathLike):
        super().__init__(errno.ENOSPC, "no space left on device", str(path))

    def __str__(self) -> str:
        return (f"cannot write {self.filename}: no space left on device; free space there or write "
                "elsewhere (the last complete file of that name, e.g. the last checkpoint, is kept)")


def is_disk_full(exc: BaseException) -> bool:
    """True for an OSError (or an h5py/HDF5 error wrapping one) caused by a full disk or quota."""
    if isinstance(exc, OSError) and exc.errno in _NO_SPACE:
        return True
    text = str(exc).lower()
    return isinstance(exc, OSError) and ("no space left" in text or "disk quota" in text)


def temporary_name(path: Path) -> Path:
    """The temporary file :func:`atomic_path` writes before replacing ``path``."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; when the body succeeds, move it onto ``path``.

    The parent directory is created.  The temporary file is removed when the body raises;
    a full disk raises :class:`DiskFullError` naming ``path``.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = temporary_name(target)
    try:
        yield temporary
        os.replace(temporary, target)
    except OSError as exc:
        if is_disk_full(exc) and not isinstance(exc, DiskFullError):
            raise DiskFullError(target) from exc
        raise
    finally:
        if temporary.exists():
            temporary.unlink()


def write_bytes(path: str | os.PathLike, write: Callable[[IO[bytes]], Any]) -> Path:
    """Write ``path`` atomically through ``write(binary file object)``; returns the path."""
    with atomic_path(path) as temporary, open(temporary, "wb") as handle:
        write(handle)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    return write_bytes(path, lambda handle: handle.write(text.encode("utf-8")))


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` as indented, key-sorted JSON to ``path`` atomically; returns the path."""
    return write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


@contextmanager
def disk_errors(path: str | os.PathLike) -> Iterator[None]:
    """Report a full disk met by a non-atomic write (an appended log row) as DiskFullError naming ``path``."""
    try:
        yield
    except OSError as exc:
        if is_disk_full(exc) and not isinstance(exc, DiskFullError):
            raise DiskFullError(path) from exc
        raise


def remove_stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Remove the temporary files that killed writers left in ``directory`` (not recursive); returns them."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    stale = [p for p in directory.iterdir() if p.is_file() and _TEMPORARY.match(p.name)]
    for path in stale:
        path.unlink(missing_ok=True)
    return stale
