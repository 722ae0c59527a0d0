"""JSON records of the inference dataclasses: field order kept, the paper's names for the short field names.

Code says ``lam`` and ``ret`` (``lambda`` and ``return`` are Python keywords); stored results, ``--json``
output and the report say ``lambda`` and ``return``. :class:`Record` does that renaming once.
"""

from __future__ import annotations

import dataclasses
from typing import Any

#: Field name in code → key in records.
RENAMES = {"lam": "lambda", "ret": "return", "lam_lo": "lambda_lo", "lam_hi": "lambda_hi"}


def as_record(value: Any) -> Any:
    """A dataclass (or list of them) as JSON-ready dicts with :data:`RENAMES` applied at every level."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {RENAMES.get(f.name, f.name): as_record(getattr(value, f.name)) for f in dataclasses.fields(value)}
        out.update(value.derived() if isinstance(value, Record) else {})
        return out
    if isinstance(value, (list, tuple)):
        return [as_record(v) for v in value]
    if isinstance(value, dict):
        return {k: as_record(v) for k, v in value.items()}
    return value


#: The knob of a deployed policy, by its own name: λ of z_λ = z_r − λ·z_c, or CRL_FB's tightness κ.
KNOBS = ("lambda", "kappa")


def knob_of(row: dict[str, Any]) -> tuple[str, Any]:
    """(name, value) of the knob a record holds: ``lambda``, else ``kappa`` (a CRL_FB record), else (lambda, None)."""
    for name in KNOBS:
        if row.get(name) is not None:
            return name, row[name]
    return "lambda", None


class Record:
    """Mixin of the result dataclasses: ``to_dict()`` is :func:`as_record`; ``derived()`` adds computed keys."""

    def derived(self) -> dict[str, Any]:
        return {}

    def to_dict(self) -> dict[str, Any]:
        return as_record(self)
