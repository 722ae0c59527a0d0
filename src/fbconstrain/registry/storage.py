"""Writing registry files safely: write to a hidden temporary file, move it into place only when whole, and
turn a full or refused disk into one :class:`StorageError` instead of a crash or a half file."""

from __future__ import annotations

import contextlib
import errno
import glob
import io
import os
import re
import secrets
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import h5py

from fbconstrain.errors import RegistryError, StorageError

TMP_PREFIX = ".fbc-tmp-"
#: errno values that mean "this storage cannot take the write" (full, too large, read-only, refused).
_STORAGE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EIO}


def storage_cause(exc: BaseException) -> str | None:
    """The cause of a failed write (e.g. "File too large", "No space left on device"), or ``None`` where the
    exception is not a storage failure. Reads ``errno`` of an ``OSError`` and the ``errno = N`` that HDF5 puts
    in the messages of the errors h5py raises (``OSError`` and ``RuntimeError``)."""
    if isinstance(exc, StorageError):
        return None
    code = getattr(exc, "errno", None) if isinstance(exc, OSError) else None
    if code is None and isinstance(exc, (OSError, RuntimeError)):
        m = re.search(r"errno = (\d+)", str(exc))
        code = int(m.group(1)) if m else None
        if code is None and isinstance(exc, OSError) and re.search(r"write failed|unable to flush|Can't write",
                                                                    str(exc), re.I):
            return "write failed (" + str(exc).splitlines()[0][:120] + ")"
    if code in _STORAGE_ERRNOS:
        return os.strerror(code)
    return None


class GuardedFile(io.RawIOBase):
    """The file HDF5 writes a registry object through (h5py's file-object driver).

    HDF5 cannot recover from a failed write: the errors come back later from object frees, out of any
    ``try``, and closing the file then crashes the process. So a write that fails (disk full, ``ulimit -f``,
    quota, I/O error) is recorded, not reported to HDF5, and from then on writes are kept in memory only, so
    that HDF5 goes on and closes cleanly; :meth:`check` raises the recorded failure as a
    :class:`StorageError` (writers call it after each large piece, e.g. a dataset episode).
    """

    def __init__(self, path: Path, mode: str = "w+b"):
        super().__init__()
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_RDWR | (os.O_CREAT | os.O_TRUNC if mode.startswith("w") else 0), 0o644)
        self._pos = 0
        self._size = os.fstat(self._fd).st_size
        self.error: OSError | None = None
        self._overlay: dict[int, bytes] = {}  # writes after a failure: offset → bytes, never on disk

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        base = {0: 0, 1: self._pos, 2: self._size}[whence]
        self._pos = base + int(offset)
        return self._pos

    def tell(self) -> int:
        return self._pos

    def readinto(self, buffer: Any) -> int:
        view = memoryview(buffer).cast("B")
        kept = self._overlay.get(self._pos)
        if kept is not None and len(kept) >= len(view):
            view[:] = kept[: len(view)]
            n = len(view)
        else:
            data = os.pread(self._fd, len(view), self._pos)
            n = len(data)
            view[:n] = data
        self._pos += n
        return n

    def write(self, data: Any) -> int:
        view = memoryview(data).cast("B")
        total, done = len(view), 0
        if self.error is None:
            try:
                while done < total:
                    done += os.pwrite(self._fd, view[done:], self._pos + done)
            except OSError as exc:
                self.error = exc
        if done < total:
            self._overlay[self._pos + done] = bytes(view[done:])
        self._pos += total
        self._size = max(self._size, self._pos)
        return total

    def truncate(self, size: int | None = None) -> int:
        size = self._pos if size is None else int(size)
        if self.error is None:
            try:
                os.ftruncate(self._fd, size)
            except OSError as exc:
                self.error = exc
        self._size = size
        return size

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            try:
                os.close(fd)
            except OSError as exc:
                self.error = self.error or exc
        super().close()

    def check(self, target: Path | None = None) -> None:
        """Raise the first failed write as one :class:`StorageError` naming ``target`` (default: this file)."""
        if self.error is not None:
            cause = self.error.strerror or str(self.error)
            raise StorageError(f"cannot write {target or self.path}: {cause} (nothing was stored)")


@dataclass
class Writer:
    """Handle yielded by :meth:`Registry.create`: write payload into ``file``; ``meta`` is saved on commit.
    :meth:`check` raises a write that failed meanwhile (disk full) at once, instead of at the commit."""

    id: str
    file: h5py.File
    meta: dict[str, Any] = field(default_factory=dict)
    guard: GuardedFile | None = None
    target: Path | None = None

    def check(self) -> None:
        if self.guard is not None:
            self.guard.check(self.target)


@contextlib.contextmanager
def staged(final: Path, obj_id: str, overwrite: bool, copy_from: Path | None = None) -> Iterator[GuardedFile]:
    """A :class:`GuardedFile` on a hidden temporary file beside ``final`` (empty, or a copy of ``copy_from``),
    committed to ``final`` when the block ends cleanly; on any failure it is removed and nothing is stored."""
    _make_folder(final.parent)
    tmp = final.parent / f"{TMP_PREFIX}{obj_id}-{os.getpid()}-{secrets.token_hex(3)}.h5"
    guard: GuardedFile | None = None
    try:
        if copy_from is not None:
            shutil.copyfile(copy_from, tmp)
        guard = GuardedFile(tmp, "w+b" if copy_from is None else "r+b")
        yield guard
        guard.close()
        guard.check(final)
        _commit(tmp, final, overwrite)
    except BaseException as exc:
        if guard is not None:
            guard.close()
        _discard(tmp)
        _raise_storage(exc, final)
        raise


def _commit(tmp: Path, final: Path, overwrite: bool) -> None:
    """Move a finished temporary file into place atomically. Without ``overwrite`` a hard link, which fails
    if ``final`` appeared meanwhile (another process, e.g. a sweep worker on a shared registry, with the same
    id), so an object is never replaced unasked; where the filesystem has no hard links, a rename."""
    if overwrite:
        os.replace(tmp, final)
        return
    try:
        os.link(tmp, final)
    except FileExistsError:
        raise RegistryError(f"{final.stem} already exists (written by another process meanwhile)") from None
    except OSError:  # no hard links here (some network or FUSE filesystems)
        os.replace(tmp, final)
        return
    tmp.unlink()


def _side_files(path: Path) -> list[Path]:
    """The side files (``<id>.metrics.csv`` …) of the object stored at ``path``: named by the file's id, never by
    a header field, and never those of a longer id that starts with this one and a dot (``x.v2.metrics.csv``
    belongs to ``x.v2``, not to ``x``)."""
    stem = path.name[: -len(".h5")]
    longer = [q.name[: -len(".h5")] + "." for q in path.parent.glob(f"{glob.escape(stem)}.*.h5")]
    return [p for p in path.parent.glob(f"{glob.escape(stem)}.*")
            if p.suffix != ".h5" and not any(p.name.startswith(other) for other in longer)]


def _make_folder(folder: Path) -> None:
    """Create a kind's folder; one :class:`StorageError` where it cannot be (read-only, a file in its place)."""
    if folder.exists() and not folder.is_dir():
        raise StorageError(f"registry folder {folder} is a file, not a folder: nothing can be stored there")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"registry folder {folder} cannot be created: {exc.strerror or exc}") from None


def _discard(tmp: Path) -> None:
    """Remove a temporary file, whatever state the failed write left it in."""
    with contextlib.suppress(OSError):
        tmp.unlink()


def _raise_storage(exc: BaseException, final: Path) -> None:
    """Re-raise a failed write (disk full, file too large, read-only folder) as one :class:`StorageError`."""
    cause = storage_cause(exc)
    if cause is not None:
        raise StorageError(f"cannot write {final}: {cause} (nothing was stored)") from None
