"""The HDF5 registry: one file per object (dataset, model, embedding, result), atomic writes, provenance.

Layout: ``<root>/<kind>s/<id>.h5``. Every file carries the schema name and version, its kind, id, domain,
creation time, package version, seed, the spec that made it and the ids of its inputs, so the chain
dataset → model → embedding → result is always traceable. Writes go to a hidden temporary file in the same
folder and are moved into place (a hard link, or ``os.replace``) only when complete: a crash never leaves a half file.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import io
import json
import os
import re
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import h5py
import numpy as np

from fbconstrain import __version__
from fbconstrain.errors import RegistryError, StorageError
from fbconstrain.seeds import check_seed

SCHEMA_NAME = "fbconstrain"
SCHEMA_VERSION = 1
KINDS = ("dataset", "model", "embedding", "result")
PREFIX = {"dataset": "ds", "model": "fb", "embedding": "emb", "result": "res"}
TMP_PREFIX = ".fbc-tmp-"
_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
ID_MAX_LEN = 200
ID_RULE = "letters, digits, '-', '_', '.'"
#: errno values that mean "this storage cannot take the write" (full, too large, read-only, refused).
_STORAGE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EIO}


def check_id(ref: object, what: str = "id") -> str:
    """The one validation of an object id: a plain name (``ID_RULE``), never a path (no '/', '\\', '..',
    absolute path or ``.h5`` file name). Every id passes it before it reaches the filesystem
    (:meth:`Registry.path_for`); raises :class:`RegistryError` naming ``what`` (e.g. ``--model``)."""
    text = str(ref)
    path_like = any(c in text for c in "/\\") or ".." in text or text.startswith(("~", ".")) or text.endswith(".h5")
    if path_like or len(text) > ID_MAX_LEN or not _ID_RE.match(text):
        head = "invalid id" if what == "id" else f"{what}: invalid id"
        raise RegistryError(f"{head} {text!r}: an id is a name ({ID_RULE}), not a path")
    return text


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


def default_root() -> Path:
    """Registry root: ``$FBC_HOME`` if set, else ``./checkpoints``."""
    return Path(os.environ.get("FBC_HOME") or "checkpoints")


def _short_domain(domain: str) -> str:
    """The domain's word in an id: the last word of its name (``point_mass_maze`` → ``maze``), which every
    domain's short name is (``DomainSpec.short``; tests/test_domains.py checks it). The registry, the lowest
    layer, knows no domain."""
    return domain.rsplit("_", 1)[-1]


@dataclass
class Entry:
    """One stored object, as read from its HDF5 header (no payload loaded)."""

    id: str
    kind: str
    domain: str
    path: Path
    created: str
    package_version: str
    seed: int | None
    spec: dict[str, Any]
    inputs: list[str]
    meta: dict[str, Any]
    schema_version: int = SCHEMA_VERSION
    created_ns: int = 0

    @property
    def size_bytes(self) -> int:
        return self.path.stat().st_size

    def header(self) -> dict[str, Any]:
        """JSON-ready view of the header (for ``registry show`` and ``--json``)."""
        return {
            "id": self.id,
            "kind": self.kind,
            "domain": self.domain,
            "created": self.created,
            "package_version": self.package_version,
            "schema_version": self.schema_version,
            "seed": self.seed,
            "inputs": self.inputs,
            "path": str(self.path),
            "size_bytes": self.size_bytes,
            "spec": self.spec,
            "meta": self.meta,
        }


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


def _json_attr(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=json_default)


def json_default(o: Any) -> Any:
    """``json.dumps``' ``default`` for headers and ``--json`` output: numpy scalars and arrays, paths."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_header(path: Path) -> Entry:
    """Read and validate an object's header; raise :class:`RegistryError` for foreign/corrupt/newer files."""
    path = Path(path)
    if not path.is_file():
        raise RegistryError(f"no such registry file: {path}")
    try:
        with h5py.File(path, "r") as f:
            return _header_from_attrs(path, f.attrs)
    except RegistryError:
        raise
    except (OSError, KeyError, ValueError, json.JSONDecodeError) as exc:
        raise RegistryError(f"{path}: not a readable fbconstrain HDF5 file (corrupt or truncated: {exc})") from None


def _header_from_attrs(path: Path, attrs: h5py.AttributeManager) -> Entry:
    if attrs.get("fbc_schema") != SCHEMA_NAME:
        raise RegistryError(f"{path}: foreign HDF5 file (no fbconstrain schema header)")
    version = int(attrs.get("schema_version", -1))
    if version > SCHEMA_VERSION:
        raise RegistryError(
            f"{path}: written by a newer fbconstrain (schema {version} > {SCHEMA_VERSION}); upgrade fbconstrain"
        )
    if version < 1:
        raise RegistryError(f"{path}: invalid schema version {version}")
    kind = str(attrs["kind"])
    if kind not in KINDS:
        raise RegistryError(f"{path}: unknown object kind {kind!r}")
    seed = attrs.get("seed", -1)
    return Entry(
        id=str(attrs["id"]),
        kind=kind,
        domain=str(attrs["domain"]),
        path=path,
        created=str(attrs["created"]),
        package_version=str(attrs["package_version"]),
        seed=None if int(seed) < 0 else int(seed),
        spec=json.loads(attrs["spec"]),
        inputs=list(json.loads(attrs["inputs"])),
        meta=json.loads(attrs["meta"]),
        schema_version=version,
        created_ns=int(attrs.get("created_ns", 0)),
    )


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


class Registry:
    """The store of datasets, models, embeddings and results under one root folder."""

    def __init__(self, root: str | os.PathLike[str] | None = None):
        self.root = Path(root) if root is not None else default_root()
        if self.root.exists() and not self.root.is_dir():
            raise RegistryError(f"registry root {self.root} is a file, not a folder "
                                "(check --registry / $FBC_HOME)")

    # ------------------------------------------------------------------ paths and ids
    def folder(self, kind: str) -> Path:
        if kind not in KINDS:
            raise RegistryError(f"unknown kind {kind!r}; choose one of {', '.join(KINDS)}")
        return self.root / f"{kind}s"

    def path_for(self, kind: str, id: str, what: str = "id") -> Path:
        """``<root>/<kind>s/<id>.h5``; the id is validated first (:func:`check_id`): it never leaves the folder."""
        return self.folder(kind) / f"{check_id(id, what)}.h5"

    def check_writable(self, *kinds: str) -> "Registry":
        """Refuse, before any work starts, a registry whose ``kinds`` folders cannot take a new file (read-only,
        not a folder, no space for even a probe): a :class:`StorageError` naming the folder and the cause.
        Returns the registry, so a command can write ``Registry(path).check_writable("result")``."""
        for kind in kinds or KINDS:
            folder = self.folder(kind)
            while not folder.exists() and folder.parent != folder:  # a folder made later: its nearest ancestor
                folder = folder.parent
            if not folder.is_dir():
                raise StorageError(f"registry folder {folder} is a file, not a folder: nothing can be stored there")
            try:
                probe = folder / f"{TMP_PREFIX}probe-{os.getpid()}-{secrets.token_hex(3)}"
                with open(probe, "wb") as fh:
                    fh.write(b"\0")
                probe.unlink()
            except OSError as exc:
                raise StorageError(f"registry folder {folder} is not writable: "
                                   f"{exc.strerror or exc} (check --registry / $FBC_HOME)") from None
        return self

    @staticmethod
    def new_id(kind: str, domain: str) -> str:
        """A fresh, sortable, human-readable id, e.g. ``fb-maze-20261214-071500-3fa2``."""
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        return f"{PREFIX[kind]}-{_short_domain(domain)}-{stamp}-{secrets.token_hex(2)}"

    # ------------------------------------------------------------------ writing
    @contextlib.contextmanager
    def create(
        self,
        kind: str,
        *,
        domain: str,
        spec: dict[str, Any] | None = None,
        seed: int | None = None,
        inputs: list[str] | None = None,
        meta: dict[str, Any] | None = None,
        id: str | None = None,
        overwrite: bool = False,
    ) -> Iterator[Writer]:
        """Write a new object atomically: yield a :class:`Writer` on a temporary file, rename on success.

        With ``overwrite=True`` and an existing ``id`` the object is replaced in one rename (used by
        periodic training checkpoints). On any exception the temporary file is removed.
        """
        obj_id = id or self.new_id(kind, domain)
        final = self.path_for(kind, obj_id)
        if seed is not None:
            check_seed(seed, "seed")
        if final.exists() and not overwrite:
            raise RegistryError(f"{kind} {obj_id} already exists")
        _make_folder(final.parent)
        tmp = final.parent / f"{TMP_PREFIX}{obj_id}-{os.getpid()}-{secrets.token_hex(3)}.h5"
        guard: GuardedFile | None = None
        try:
            guard = GuardedFile(tmp)
            with h5py.File(guard, "w") as f:
                writer = Writer(id=obj_id, file=f, meta=dict(meta or {}), guard=guard, target=final)
                yield writer
                a = f.attrs
                a["fbc_schema"] = SCHEMA_NAME
                a["schema_version"] = SCHEMA_VERSION
                a["kind"] = kind
                a["id"] = obj_id
                a["domain"] = domain
                a["created"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
                a["created_ns"] = time.time_ns()
                a["package_version"] = __version__
                a["seed"] = -1 if seed is None else int(seed)
                a["spec"] = _json_attr(spec or {})
                a["inputs"] = _json_attr(list(inputs or []))
                a["meta"] = _json_attr(writer.meta)
            guard.close()
            guard.check(final)
            _commit(tmp, final, overwrite)
        except BaseException as exc:
            if guard is not None:
                guard.close()
            _discard(tmp)
            _raise_storage(exc, final)
            raise

    # ------------------------------------------------------------------ reading
    def resolve(self, ref: str, kind: str | None = None, what: str = "id") -> Entry:
        """Find an object by id (a name, never a path: :func:`check_id`) and validate its header."""
        check_id(ref, what)
        kinds = [kind] if kind else list(KINDS)
        paths = [self.path_for(k, ref) for k in kinds if self.path_for(k, ref).is_file()]
        if not paths:
            raise RegistryError(f"no {kind or 'object'} with id {ref!r} in registry {self.root}")
        entry = read_header(paths[0])
        if kind and entry.kind != kind:
            raise RegistryError(f"{ref} is a {entry.kind}, not a {kind}")
        return entry

    def open(self, ref: "str | Entry", kind: str | None = None) -> h5py.File:
        """Open a validated object (an id, or an :class:`Entry` already resolved) read-only (caller closes)."""
        entry = ref if isinstance(ref, Entry) else self.resolve(ref, kind)
        try:
            return h5py.File(entry.path, "r")
        except OSError as exc:
            raise RegistryError(f"{entry.path}: cannot open ({exc})") from None

    def scan(self, kind: str | None = None) -> tuple[list[Entry], list[tuple[Path, str]]]:
        """All whole objects (oldest first) and the files that were refused, with the reason."""
        entries: list[Entry] = []
        problems: list[tuple[Path, str]] = []
        for k in [kind] if kind else KINDS:
            folder = self.folder(k)
            if not folder.is_dir():
                continue
            for path in sorted(folder.glob("*.h5")):
                if path.name.startswith("."):
                    continue  # temporary file of a writer in progress (or killed)
                try:
                    entries.append(read_header(path))
                except RegistryError as exc:
                    problems.append((path, str(exc)))
        entries.sort(key=lambda e: (e.created_ns, e.id))
        return entries, problems

    def list(
        self, kind: str | None = None, domain: str | None = None, where: Callable[[Entry], bool] | None = None
    ) -> list[Entry]:
        entries, _ = self.scan(kind)
        if domain is not None:
            entries = [e for e in entries if e.domain == domain]
        if where is not None:
            entries = [e for e in entries if where(e)]
        return entries

    def latest(
        self, kind: str, domain: str | None = None, where: Callable[[Entry], bool] | None = None
    ) -> Entry | None:
        """The newest object of a kind (and domain), or ``None``."""
        entries = self.list(kind, domain, where)
        return entries[-1] if entries else None

    def copy(self, ref: str, new_id: str, into: "Registry | None" = None) -> Entry:
        """Copy an object under a new id (optionally into another registry), atomically; side files follow."""
        import shutil

        entry = self.resolve(ref)
        dest = into or self
        final = dest.path_for(entry.kind, new_id, "new id")
        if final.exists():
            raise RegistryError(f"{entry.kind} {new_id} already exists in {dest.root}")
        _make_folder(final.parent)
        tmp = final.parent / f"{TMP_PREFIX}{new_id}-{os.getpid()}-{secrets.token_hex(3)}.h5"
        guard: GuardedFile | None = None
        try:
            shutil.copyfile(entry.path, tmp)
            guard = GuardedFile(tmp, "r+b")
            with h5py.File(guard, "r+") as f:
                f.attrs["id"] = new_id
            guard.close()
            guard.check(final)
            _commit(tmp, final, overwrite=False)
        except BaseException as exc:
            if guard is not None:
                guard.close()
            _discard(tmp)
            _raise_storage(exc, final)
            raise
        copied: list[Path] = []
        try:
            for side in _side_files(entry.path):
                copied.append(final.parent / (new_id + side.name[len(entry.path.stem):]))
                shutil.copyfile(side, copied[-1])
        except OSError as exc:  # the copy is whole or not there at all
            for p in [final, *copied]:
                _discard(p)
            raise StorageError(f"cannot write {copied[-1]}: {exc.strerror or exc} (nothing was stored)") from None
        return read_header(final)

    def stale_temporaries(self) -> list[Path]:
        """Temporary files left by writers that were killed mid-write (never listed as objects)."""
        return sorted(p for k in KINDS if self.folder(k).is_dir() for p in self.folder(k).glob(f"{TMP_PREFIX}*"))

    def rm(self, ref: str) -> Entry:
        """Delete an object and its side files (``<id>.metrics.csv`` …), all inside its kind's folder."""
        entry = self.resolve(ref)
        sides = _side_files(entry.path)
        try:
            entry.path.unlink()
            for side in sides:
                side.unlink()
        except OSError as exc:
            raise StorageError(f"cannot remove {entry.path}: {exc.strerror or exc}") from None
        return entry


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
