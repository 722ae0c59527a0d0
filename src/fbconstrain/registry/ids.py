"""Object ids: the one check that an id is a plain name, never a path, and the naming of fresh ids."""

from __future__ import annotations

import re
import secrets
import time

from fbconstrain.errors import RegistryError

PREFIX = {"dataset": "ds", "model": "fb", "embedding": "emb", "result": "res", "frontier": "frt"}
_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
ID_MAX_LEN = 200
ID_RULE = "letters, digits, '-', '_', '.'"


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


def fresh_id(kind: str, domain: str) -> str:
    """A fresh, sortable, human-readable id, e.g. ``fb-maze-20261214-071500-3fa2``."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    return f"{PREFIX[kind]}-{_short_domain(domain)}-{stamp}-{secrets.token_hex(2)}"


def _short_domain(domain: str) -> str:
    """The domain's word in an id: the last word of its name (``point_mass_maze`` → ``maze``), which every
    domain's short name is (``DomainSpec.short``; tests/test_domains.py checks it). The registry, the lowest
    layer, knows no domain."""
    return domain.rsplit("_", 1)[-1]
