"""The HDF5 registry: one file per object (dataset, model, embedding, result), atomic writes, provenance.

Layout: ``<root>/<kind>s/<id>.h5``. Every file carries the schema name and version, its kind, id, domain,
creation time, package version, seed, the spec that made it and the ids of its inputs, so the chain
dataset → model → embedding → result is always traceable. Writes go to a hidden temporary file in the same
folder and are moved into place (a hard link, or ``os.replace``) only when complete: a crash never leaves a half file.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from pathlib import Path
from typing import Any, Callable, Iterator

import h5py

from fbconstrain.errors import RegistryError, StorageError
from fbconstrain.registry.entry import KINDS, SCHEMA_NAME, SCHEMA_VERSION, Entry, json_default, read_header, write_header
from fbconstrain.registry.ids import ID_MAX_LEN, ID_RULE, PREFIX, check_id, fresh_id
from fbconstrain.registry.storage import (
    TMP_PREFIX,
    GuardedFile,
    Writer,
    _discard,
    _side_files,
    staged,
    storage_cause,
)
from fbconstrain.seeds import check_seed

__all__ = [
    "ID_MAX_LEN",
    "ID_RULE",
    "KINDS",
    "PREFIX",
    "SCHEMA_NAME",
    "SCHEMA_VERSION",
    "TMP_PREFIX",
    "Entry",
    "GuardedFile",
    "Registry",
    "Writer",
    "check_id",
    "default_root",
    "json_default",
    "read_header",
    "storage_cause",
]


def default_root() -> Path:
    """Registry root: ``$FBC_HOME`` if set, else ``./checkpoints``."""
    return Path(os.environ.get("FBC_HOME") or "checkpoints")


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
        return fresh_id(kind, domain)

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
        with staged(final, obj_id, overwrite) as guard, h5py.File(guard, "w") as f:
            writer = Writer(id=obj_id, file=f, meta=dict(meta or {}), guard=guard, target=final)
            yield writer
            write_header(f.attrs, kind=kind, id=obj_id, domain=domain, seed=seed, spec=spec, inputs=inputs,
                         meta=writer.meta)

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
        entry = self.resolve(ref)
        dest = into or self
        final = dest.path_for(entry.kind, new_id, "new id")
        if final.exists():
            raise RegistryError(f"{entry.kind} {new_id} already exists in {dest.root}")
        with staged(final, new_id, overwrite=False, copy_from=entry.path) as guard, h5py.File(guard, "r+") as f:
            f.attrs["id"] = new_id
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
