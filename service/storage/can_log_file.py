"""A run's raw CAN log (BLF or ASC, python-can's writers) that reaches the disk whole at each flush.

python-can's ``BLFWriter`` keeps up to 128 KiB of frames in memory before it compresses them into a
container, and both writers go through a buffered file: after a crash the file may end inside an
object, which ``BLFReader`` rejects (``struct.error`` on a short object header), or miss minutes of
traffic. Here the writer's output goes to a ``StagedFile``: bytes collect in memory and ``commit``
hands them to the kernel in whole objects (BLF containers, ASC lines), then ``fsync``. So the file
on disk always ends at an object boundary (a kill -9 does not undo an ``os.write``; a power cut
keeps everything up to the last ``fsync``), ``can.LogReader`` reads it up to the last flush, and
the file header (written first, committed at open) is always present. ``flush()`` closes the open
BLF container (python-can's ``BLFWriter._flush``, the one place its container boundary is set).
A failed write raises ``StoreWriteError`` ("disk full writing CAN log ...: No space left on device").
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import can
from pzdrig.service.storage.durable import StoreWriteError, fsync_dir

STORE = "CAN log"


class StagedFile(io.RawIOBase):
    """A write-only file whose appended bytes reach the disk only at ``commit`` (one write + fsync).

    Writes at the end are staged in memory; a write before the end (the BLF header rewritten at
    ``stop``) first commits what is staged, then overwrites in place.
    """

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path
        try:
            self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise StoreWriteError(STORE, path, exc) from exc
        self._staged = bytearray()
        self._committed = 0  # bytes on disk
        self._pos = 0

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def fileno(self) -> int:
        return self._fd

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        end = self._committed + len(self._staged)
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: end}[whence]
        self._pos = max(0, min(base + offset, end))
        return self._pos

    def write(self, data) -> int:  # noqa: ANN001 - bytes-like, as io.RawIOBase.write
        data = bytes(data)
        end = self._committed + len(self._staged)
        if self._pos == end:
            self._staged += data
        else:
            self.commit()
            self._guarded(os.pwrite, self._fd, data, self._pos)
            self._committed = max(self._committed, self._pos + len(data))
        self._pos += len(data)
        return len(data)

    def commit(self) -> None:
        """Write the staged bytes and fsync; ``StoreWriteError`` if the disk refuses them."""
        while self._staged:
            written = self._guarded(os.pwrite, self._fd, self._staged, self._committed)
            del self._staged[:written]
            self._committed += written
        self._guarded(os.fsync, self._fd)

    def close(self) -> None:
        if self.closed:
            return
        try:
            self.commit()
        finally:
            os.close(self._fd)
            super().close()

    def _guarded(self, call, *args):  # noqa: ANN001, ANN202
        try:
            return call(*args)
        except OSError as exc:
            raise StoreWriteError(STORE, self.path, exc) from exc


class DurableBLFWriter(can.BLFWriter):
    """``can.BLFWriter`` on a ``StagedFile``; ``flush()`` writes every frame so far to the disk."""

    def __init__(self, path: Path, **kwargs) -> None:  # noqa: ANN003 - BLFWriter's options
        self.staged = StagedFile(path)
        super().__init__(self.staged, **kwargs)
        self.frames_committed = 0
        self.staged.commit()  # the file header: the file opens from now on
        fsync_dir(path.parent)

    def flush(self) -> None:
        while self._buffer_size > 0:  # close the open container(s): python-can cuts at 128 KiB
            self._flush()
        self.staged.commit()
        self.frames_committed = self.object_count


class DurableASCWriter(can.ASCWriter):
    """``can.ASCWriter`` on a ``StagedFile``; ``flush()`` writes every whole line so far to the disk."""

    def __init__(self, path: Path, **kwargs) -> None:  # noqa: ANN003 - ASCWriter's options
        self.staged = StagedFile(path)
        self._frames = 0
        super().__init__(io.TextIOWrapper(self.staged, encoding="ascii", newline="\n", write_through=True),
                         **kwargs)
        self.frames_committed = 0
        self.flush()
        fsync_dir(path.parent)

    def on_message_received(self, msg: can.Message) -> None:
        super().on_message_received(msg)
        self._frames += 1

    def flush(self) -> None:
        self.file.flush()
        self.staged.commit()
        self.frames_committed = self._frames


def open_can_log(path: Path) -> DurableBLFWriter | DurableASCWriter:
    """The durable writer for ``path`` by its suffix (``.blf`` or ``.asc``)."""
    suffix = path.suffix.lower()
    if suffix == ".blf":
        return DurableBLFWriter(path)
    if suffix == ".asc":
        return DurableASCWriter(path)
    raise ValueError(f"CAN log {path}: format {suffix!r} is not one of .blf, .asc")
