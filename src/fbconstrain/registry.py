"""The HDF5 registry: one file per object (dataset, model, embedding, result), atomic writes, provenance.

Layout: ``<root>/<kind>s/<id>.h5``. Every file carries the schema name and version, its kind, id, domain,
creation time, package version, seed, the spec that made it and the ids of its inputs, so the chain
dataset → model → embedding → result is always traceable. Writes go to a hidden temporary file in the same
folder and are moved into place (a hard link, or ``os.replace``) only when complete: a crash never leaves a half file.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import h5py

from fbconstrain import __version__
from fbconstrain.errors import RegistryError

SCHEMA_NAME = "fbconstrain"
SCHEMA_VERSION = 1
KINDS = ("dataset", "model", "embedding", "result")
PREFIX = {"dataset": "ds", "model": "fb", "embedding": "emb", "result": "res"}
TMP_PREFIX = ".fbc-tmp-"
_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


def default_root() -> Path:
    """Registry root: ``$FBC_HOME`` if set, else ``./checkpoints``."""
    return Path(os.environ.get("FBC_HOME") or "checkpoints")


def _short_domain(domain: str) -> str:
    return "maze" if domain == "point_mass_maze" else domain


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


@dataclass
class Writer:
    """Handle yielded by :meth:`Registry.create`: write payload into ``file``; ``meta`` is saved on commit."""

    id: str
    file: h5py.File
    meta: dict[str, Any] = field(default_factory=dict)


def _json_attr(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=_json_default)


def _json_default(o: Any) -> Any:
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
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

    def path_for(self, kind: str, id: str) -> Path:
        return self.folder(kind) / f"{id}.h5"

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
        if not _ID_RE.match(obj_id):
            raise RegistryError(f"invalid object id {obj_id!r}")
        final = self.path_for(kind, obj_id)
        if final.exists() and not overwrite:
            raise RegistryError(f"{kind} {obj_id} already exists")
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.parent / f"{TMP_PREFIX}{obj_id}-{os.getpid()}-{secrets.token_hex(3)}.h5"
        try:
            with h5py.File(tmp, "w") as f:
                writer = Writer(id=obj_id, file=f, meta=dict(meta or {}))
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
            _commit(tmp, final, overwrite)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            raise

    # ------------------------------------------------------------------ reading
    def resolve(self, ref: str, kind: str | None = None) -> Entry:
        """Find an object by id (or by path to an ``.h5`` file) and validate its header."""
        candidate = Path(ref)
        if ref.endswith(".h5") and candidate.is_file():
            entry = read_header(candidate)
        else:
            kinds = [kind] if kind else list(KINDS)
            paths = [self.path_for(k, ref) for k in kinds if self.path_for(k, ref).is_file()]
            if not paths:
                what = kind or "object"
                raise RegistryError(f"no {what} with id {ref!r} in registry {self.root}")
            entry = read_header(paths[0])
        if kind and entry.kind != kind:
            raise RegistryError(f"{ref} is a {entry.kind}, not a {kind}")
        return entry

    def open(self, ref: str, kind: str | None = None) -> h5py.File:
        """Open a validated object read-only (caller closes; use as a context manager)."""
        entry = self.resolve(ref, kind)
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
        if not _ID_RE.match(new_id):
            raise RegistryError(f"invalid object id {new_id!r}")
        final = dest.path_for(entry.kind, new_id)
        if final.exists():
            raise RegistryError(f"{entry.kind} {new_id} already exists in {dest.root}")
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.parent / f"{TMP_PREFIX}{new_id}-{os.getpid()}-{secrets.token_hex(3)}.h5"
        try:
            shutil.copyfile(entry.path, tmp)
            with h5py.File(tmp, "a") as f:
                f.attrs["id"] = new_id
            _commit(tmp, final, overwrite=False)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            raise
        for side in entry.path.parent.glob(f"{entry.id}.*"):
            if side.suffix != ".h5":
                shutil.copyfile(side, final.parent / (new_id + side.name[len(entry.id):]))
        return read_header(final)

    def stale_temporaries(self) -> list[Path]:
        """Temporary files left by writers that were killed mid-write (never listed as objects)."""
        return sorted(p for k in KINDS if self.folder(k).is_dir() for p in self.folder(k).glob(f"{TMP_PREFIX}*"))

    def rm(self, ref: str) -> Entry:
        entry = self.resolve(ref)
        entry.path.unlink()
        for side in entry.path.parent.glob(f"{entry.id}.*"):
            if side.suffix != ".h5":
                side.unlink()
        return entry
