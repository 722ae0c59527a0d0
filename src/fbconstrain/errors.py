"""Typed errors of the engine. The CLI turns any ``FbcError`` into one red line and exit code 2."""

import difflib
import re


class FbcError(Exception):
    """Base class: an error the user can fix (bad input, missing object, refused file)."""


class SpecError(FbcError):
    """A run spec (flags or spec file) failed validation."""


class UnknownTaskError(FbcError):
    """A task or domain name that is not in the task registry."""


class RegistryError(FbcError):
    """A registry object is missing, foreign, corrupt or of a newer schema."""


class DataError(FbcError):
    """A dataset (or imported ExORL buffer) is malformed or does not fit its domain."""


class DomainMismatchError(FbcError):
    """Two objects (dataset, model, embedding, task) belong to different domains or models."""


class StorageError(FbcError):
    """A write was refused or failed: registry or output folder not writable, disk full, file too large.
    The message names the path and the cause; no partial file is left behind."""


class TrainingError(FbcError):
    """Training cannot go on (e.g. a non-finite loss); the last good checkpoint is kept."""


def near_miss(value: object, choices: list[str]) -> str:
    """``" (did you mean 'ours'?)"`` where ``value`` is close to one of ``choices`` (difflib), else ``""``."""
    close = difflib.get_close_matches(str(value).strip().lower(), choices, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close and str(value) != close[0] else ""


def validation_message(exc: Exception, what: str = "spec", name=lambda field: field) -> str:
    """One line for a pydantic ``ValidationError``: ``invalid <what>: field: message; …``.

    ``name`` renders a field name (the CLI passes one that gives the flag, ``episodes_per_iter`` →
    ``--episodes-per-iter``); unknown fields read "unknown field".
    """
    errors = getattr(exc, "errors", None)
    if not callable(errors):
        return f"invalid {what}: {exc}"
    parts = []
    for e in errors():
        loc = ""
        for x in e.get("loc", ()):  # a list item reads "--seeds[1]", not "--seeds.--1"
            loc += f"[{x}]" if isinstance(x, int) else ("." if loc else "") + name(str(x))
        msg = "unknown field" if e.get("type") == "extra_forbidden" else str(e.get("msg", "invalid"))
        msg = msg.removeprefix("Value error, ")
        if e.get("type") == "literal_error":  # a near miss of one of the choices: say which
            msg += near_miss(e.get("input"), re.findall(r"'([^']*)'", str((e.get("ctx") or {}).get("expected", ""))))
        parts.append(f"{loc}: {msg}" if loc else msg)  # a check across fields has no single field
    return f"invalid {what}: " + "; ".join(parts)
