"""Typed errors of the engine. The CLI turns any ``FbcError`` into one red line and exit code 2."""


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


class TrainingError(FbcError):
    """Training cannot go on (e.g. a non-finite loss); the last good checkpoint is kept."""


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
        loc = ".".join(name(str(x)) for x in e.get("loc", ()))
        msg = "unknown field" if e.get("type") == "extra_forbidden" else str(e.get("msg", "invalid"))
        msg = msg.removeprefix("Value error, ")
        parts.append(f"{loc}: {msg}" if loc else msg)  # a check across fields has no single field
    return f"invalid {what}: " + "; ".join(parts)
