"""The header every registry file carries (schema, kind, id, domain, provenance): written, read, validated."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fbconstrain import __version__
from fbconstrain.errors import RegistryError

SCHEMA_NAME = "fbconstrain"
SCHEMA_VERSION = 1
KINDS = ("dataset", "model", "embedding", "result", "frontier")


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


def write_header(
    attrs: h5py.AttributeManager,
    *,
    kind: str,
    id: str,
    domain: str,
    seed: int | None,
    spec: dict[str, Any] | None,
    inputs: list[str] | None,
    meta: dict[str, Any],
) -> None:
    """Stamp a new object's header (schema, identity, creation time, package version, provenance) on ``attrs``."""
    attrs["fbc_schema"] = SCHEMA_NAME
    attrs["schema_version"] = SCHEMA_VERSION
    attrs["kind"] = kind
    attrs["id"] = id
    attrs["domain"] = domain
    attrs["created"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    attrs["created_ns"] = time.time_ns()
    attrs["package_version"] = __version__
    attrs["seed"] = -1 if seed is None else int(seed)
    attrs["spec"] = _json_attr(spec or {})
    attrs["inputs"] = _json_attr(list(inputs or []))
    attrs["meta"] = _json_attr(meta)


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
    """Validate the schema, version and kind of a header and build its :class:`Entry`."""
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
