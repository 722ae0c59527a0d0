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
