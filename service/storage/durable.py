"""Durable file writes, and the one error a failed write of a run's store becomes.

A file is durable once its data and the directory entry naming it are on the disk: ``fsync`` of the
file, then of its directory. ``replace_durably`` publishes a complete temporary file under its final
name that way (a reader, a kill -9 or a power cut sees the old file or the new one, never a part).
Any ``OSError`` (ENOSPC, EIO, EDQUOT, EFBIG ...) is raised as ``StoreWriteError``, whose message names
the store, the path and the errno text, e.g. ``disk full writing segment /d/segment-00003.parquet:
No space left on device``.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})


class StoreWriteError(Exception):
    """A write to one of a run's stores (segment, CAN log, run.json) failed."""

    def __init__(self, store: str, path: Path, error: BaseException) -> None:
        self.store = store
        self.path = Path(path)
        self.errno = getattr(error, "errno", None)
        kind = "disk full" if self.errno in DISK_FULL_ERRNOS else "write error"
        if self.errno is not None:
            text = os.strerror(self.errno)  # pyarrow's OSError carries errno but a message of its own
        else:
            text = getattr(error, "strerror", None) or f"{type(error).__name__}: {error}"
        super().__init__(f"{kind} writing {store} {self.path}: {text}")


def fsync_dir(directory: Path) -> None:
    """Make the directory's entries (a created or renamed file) durable."""
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_path(path: Path) -> None:
    with open(path, "rb") as handle:
        os.fsync(handle.fileno())


def replace_durably(tmp: Path, path: Path) -> None:
    """fsync ``tmp``, rename it to ``path``, fsync the directory."""
    fsync_path(tmp)
    os.replace(tmp, path)
    fsync_dir(path.parent)


def remove_quietly(path: Path) -> None:
    """Remove a partial temporary file after a failed write (frees the space it took)."""
    with contextlib.suppress(OSError):
        path.unlink()


def write_bytes_durably(path: Path, data: bytes, store: str) -> None:
    """Write ``data`` to ``path`` via a temporary file + ``replace_durably``; ``StoreWriteError`` on failure."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_bytes(data)
        replace_durably(tmp, path)
    except OSError as exc:
        remove_quietly(tmp)
        raise StoreWriteError(store, path, exc) from exc
